"""An external program cannot outlive texmorph, find the split through its environment, or flood
the results with its log (issue 29): real programs that fork a daemon into a session of their
own, a real `texmorph eval` killed with SIGKILL and SIGTERM, a 20 MB line of output."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from texmorph.external import LOG_HEAD_BYTES, LOG_TAIL_BYTES, load_method_file
from texmorph.registry import registry
from texmorph.runner import evaluate

PROGRAM = Path(__file__).with_name("spawn_program.py")
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process supervision is Linux's")


def spec_file(tmp: Path, mode: str, timeout: float = 120, env: dict | None = None) -> Path:
    f = tmp / f"spawn-{mode}.toml"
    env_items = ", ".join(f'{k} = "{v}"' for k, v in (env or {}).items())
    f.write_text(f'''id = "spawn-{mode}"
track = "image-pair"

[run]
python = "{sys.executable}"
command = ["{{python}}", "{PROGRAM}", "{{task}}", "{mode}"]
timeout_s = {timeout}
env = {{ {env_items} }}
''')
    return f


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in (b"Z", b"X")


def pids_of(path: Path, n: int, timeout: float = 60) -> list[int]:
    """The first ``n`` pids the program and its daemon wrote (waits for them)."""
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.is_file():
            pids = [int(x) for x in path.read_text().split()]
            if len(pids) >= n:
                return pids
        time.sleep(0.05)
    raise AssertionError(f"the program did not write {n} pids to {path} within {timeout} s")


def all_dead(pids: list[int], timeout: float = 15) -> bool:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def metrics():
    return registry.metric_specs(["coverage"])


def test_a_daemon_that_left_the_process_group_dies_at_the_timeout(tiny_split, tmp_path):
    pids = tmp_path / "pids"
    spec = load_method_file(spec_file(tmp_path, "daemon-hang", timeout=3, env={"PIDS": pids}))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    err = out.results["per_pair"]["disc-square"]["error"]
    assert "timed out after 3 s" in err and "every process it started" in err
    program, daemon = pids_of(pids, 2)
    assert all_dead([program, daemon]), "the setsid() daemon survived the timeout"


def test_a_daemon_left_behind_by_a_program_that_exits_is_killed(tiny_split, tmp_path):
    pids = tmp_path / "pids"
    spec = load_method_file(spec_file(tmp_path, "daemon-exit", env={"PIDS": pids}))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    assert out.failed == []
    assert all_dead(pids_of(pids, 2))
    log = next((out.results_path.parent / "work" / "disc-square").glob("run-*/log.txt")).read_text()
    assert "left 1 process(es) running; they were killed" in log


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killing_texmorph_eval_kills_the_program_and_its_daemon(tiny_split_dir, tmp_path, how):
    pids = tmp_path / "pids"
    f = spec_file(tmp_path, "daemon-hang", timeout=600, env={"PIDS": pids})
    env = {**os.environ, "TEXMORPH_HOME": str(tmp_path / "home")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "texmorph",
            "eval",
            "--method",
            str(f),
            "--split",
            str(tiny_split_dir),
            "--out",
            str(tmp_path / "runs"),
            "--metrics",
            "coverage",
            "--no-progress",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        program, daemon = pids_of(pids, 2)
        proc.send_signal(how)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert all_dead([program, daemon]), f"texmorph got {how.name}; its program or the daemon kept running"
    if how == signal.SIGTERM:
        assert proc.returncode == 128 + signal.SIGTERM, stderr
        assert "terminated (SIGTERM)" in stderr
        assert not (tmp_path / "runs" / "spawn-daemon-hang" / "tiny" / "predictions" / "disc-square").exists()


def test_the_program_cannot_find_the_split_through_its_environment(tiny_split, tiny_split_dir, tmp_path, monkeypatch):
    data = tiny_split_dir.parent
    for var in ("TEXMORPH_HOME", "TEXMORPH_OBJECT_CACHE", "TEXMORPH_SHARED_ASSETS"):
        monkeypatch.setenv(var, str(data / var.lower()))
    monkeypatch.setenv("PYTHONPATH", str(data))
    monkeypatch.chdir(tiny_split_dir)  # texmorph started inside the split: PWD names it
    monkeypatch.setenv("PWD", str(tiny_split_dir))
    report = tmp_path / "report.json"
    spec = load_method_file(spec_file(tmp_path, "env", env={"REPORT": report}))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    assert out.failed == []
    seen = json.loads(report.read_text())
    environ, task = seen["environ"], seen["task"]
    assert not [k for k in environ if k.startswith("TEXMORPH_")] and "PYTHONPATH" not in environ
    split_paths = {str(data), str(data.resolve())}
    leaks = [f"{k}={v}" for k, v in environ.items() if any(p in v for p in split_paths)]
    assert leaks == [], f"the program's environment names the split's folder: {leaks}"
    assert not any(p in json.dumps(task) for p in split_paths)
    assert Path(seen["cwd"]) == Path(task["input"]).parent and Path(task["input"]).is_absolute()


def test_a_flood_of_output_is_capped_in_the_log_and_in_the_results(tiny_split, tmp_path):
    spec = load_method_file(spec_file(tmp_path, "spam", env={"SPAM_BYTES": "20000000"}))
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics(), show_progress=False, pairs=["disc-square"])
    err = out.results["per_pair"]["disc-square"]["error"]
    assert "exited with status 1" in err and "characters cut" in err and "log tail cut to" in err
    assert len(err) < 5000
    assert out.results_path.stat().st_size < 100_000
    log = next((out.results_path.parent / "work" / "disc-square").glob("run-*/log.txt"))
    assert log.stat().st_size < LOG_HEAD_BYTES + LOG_TAIL_BYTES + 4096
    assert "bytes in between were left out" in log.read_text(errors="replace")
