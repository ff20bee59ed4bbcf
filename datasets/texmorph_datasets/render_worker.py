"""A render worker process: ``python -m texmorph_datasets.render_worker``.

The process pool of :mod:`texmorph_datasets.render_exec` starts one per core (a fresh
interpreter, so Mitsuba is never forked and the caller's ``__main__`` is never re-imported).
Protocol, one line per message: the parent writes a base64 pickle of ``(variant choice,
Dr.Jit threads)``, then one base64 pickled :class:`~texmorph_datasets.objects.ObjectJob`
per line (an empty line ends the worker); the worker answers JSON lines ``{"progress":
[id, k, n]}``, ``{"done": id, "meta": {...}}`` or ``{"error": id, "message": "...",
"bad_input": bool}`` (``bad_input``: the object's own fault, a
:class:`~texmorph.errors.TexmorphError`; the parent reports anything else as an internal error).
"""

from __future__ import annotations

import base64
import json
import pickle
import sys
import traceback


def main() -> int:
    out = sys.stdout
    sys.stdout = sys.stderr  # stray prints from libraries must not corrupt the protocol

    def send(msg: dict) -> None:
        out.write(json.dumps(msg) + "\n")
        out.flush()

    from texmorph.errors import TexmorphError

    from . import objects

    choice, threads = pickle.loads(base64.b64decode(sys.stdin.readline()))

    class _Q:
        def put(self, item):
            send({"progress": list(item)})

    objects.init_worker(choice, threads, _Q())
    send({"ready": True})
    for line in sys.stdin:
        line = line.strip()
        if not line:
            break
        job = pickle.loads(base64.b64decode(line))
        try:
            meta = objects.render_object(job)
            send({"done": job.obj.id, "meta": meta})
        except Exception as e:  # noqa: BLE001 - reported to the parent, per object
            send(
                {
                    "error": job.obj.id,
                    "message": f"{type(e).__name__}: {e}",
                    "bad_input": isinstance(e, TexmorphError),
                    "traceback": traceback.format_exc()[-2000:],
                }
            )
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (KeyboardInterrupt, BrokenPipeError):  # Ctrl-C reaches the whole process group: the parent says it
        sys.exit(130)
