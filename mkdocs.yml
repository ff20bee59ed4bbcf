# The documentation site and its API reference: `mkdocs build --strict` (run by .ci/run, warnings are errors).
site_name: texmorph
site_description: The open benchmark for textured 3D morphing
docs_dir: docs
site_dir: build/site
exclude_docs: |
  _ext/
nav:
  - Home: index.md
  - Quick start: quickstart.md
  - Using the benchmark:
      - Datasets: datasets.md
      - Phone captures: phone_captures.md
      - Metrics: metrics.md
      - Leaderboard: leaderboard.md
      - User study: study.md
      - 3D viewer: viewer.md
      - Clusters: cluster.md
  - Adding a method:
      - Writing a method: methods.md
      - External methods: external_methods.md
      - File formats: formats.md
      - Examples:
          - nearest-view: examples/texmorph-nearest-view/README.md
          - dissolve: examples/texmorph-dissolve/README.md
  - The reference method:
      - SemMorph3D: semmorph3d.md
      - Gaussians: gaussians.md
  - Architecture: architecture.md
  - API reference: api.md
validation:
  links:
    # links out of docs/ (README.md, benchmarks/logs/) point into the repository, which the pages are also read
    # in; tests/test_front_door.py checks that every one of them exists
    not_found: info
    anchors: warn
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [".", "gaussians", "methods", "metrics", "datasets", "leaderboard"]
          options:
            docstring_style: sphinx
            show_source: false
            extensions:
              - docs/_ext/doctest_fences.py:DoctestFences
