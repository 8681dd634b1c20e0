"""Run benchmark scripts and keep their JSON, with provenance, in ``results/benchmarks/``.

Each script of this folder prints one JSON object. This runs the named ones one after the
other (so they do not compete for the cores), each in its own process, and writes
``<out>/<name>.json`` holding::

    {"benchmark": name, "command": [...], "wall_s": ..., "result": {...the script's JSON...},
     "provenance": {commit, dirty, config_sha256 (default configuration), command_line,
                    libraries, machine (cores, load before and after), created_utc}}

The README's speed figures are read from these files. An existing file is never overwritten
(``--force`` replaces it); the output folder is checked before the first benchmark starts.

Run: ``python benchmarks/record.py ekf_step mpc_solve "stay_docked --controller mpc" ...``
(``--out DIR``, ``--force``). An item with arguments is written to ``NAME--ARGS.json`` (the
arguments joined by ``-``, e.g. ``stay_docked--controller-mpc.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from iauv_toolbox.config import load_config  # noqa: E402
from iauv_toolbox.runtime.provenance import machine, provenance  # noqa: E402


def _fail(msg: str) -> None:
    sys.stderr.write(f"record.py: error: {msg}\n")
    raise SystemExit(2)


def _split(item: str) -> tuple[str, list[str], str]:
    """``"NAME ARGS..."`` -> (name, args, file stem)."""
    words = shlex.split(item)
    if not words:
        _fail("an empty benchmark item")
    name, args = words[0], words[1:]
    slug = re.sub(r"[^A-Za-z0-9_.]+", "-", " ".join(args)).strip("-")
    return name, args, name if not slug else f"{name}--{slug}"


def run_one(name: str, args: list[str]) -> dict[str, Any]:
    """Run ``benchmarks/<name>.py ARGS`` and return its record."""
    script = ROOT / "benchmarks" / f"{name}.py"
    cmd = [sys.executable, str(script), *args]
    load_before = machine().get("load_average")
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        _fail(f"benchmark {name} exited {proc.returncode}: {proc.stderr.strip()[-300:]}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    if not lines:
        _fail(f"benchmark {name} printed no JSON object")
    result = json.loads(lines[-1])
    prov = provenance(load_config(None))
    prov["load_average_before"] = load_before
    return {
        "benchmark": name,
        "command": ["python", f"benchmarks/{name}.py", *args],
        "wall_s": round(wall, 1),
        "result": result,
        "provenance": prov,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "items",
        nargs="+",
        help='benchmark script names (without .py), each optionally with its arguments: "NAME ARGS"',
    )
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks"))
    ap.add_argument("--force", action="store_true", help="replace existing result files")
    args = ap.parse_args(argv)
    out = Path(args.out)
    items = [_split(it) for it in args.items]
    for name, _, stem in items:
        if not (ROOT / "benchmarks" / f"{name}.py").is_file():
            _fail(f"no benchmark named {name!r} (benchmarks/{name}.py)")
        if (out / f"{stem}.json").exists() and not args.force:
            _fail(f"{out / (stem + '.json')} exists (use --force to replace it)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        _fail(f"--out {out}: {err.strerror}")
    if not os.access(out, os.W_OK):
        _fail(f"--out {out}: not writable")
    for name, bargs, stem in items:
        sys.stderr.write(f"running {' '.join([name, *bargs])} ...\n")
        rec = run_one(name, bargs)
        path = out / f"{stem}.json"
        path.write_text(json.dumps(rec, indent=1) + "\n")
        sys.stderr.write(f"  {rec['wall_s']} s -> {path}\n")
        print(json.dumps({"benchmark": stem, **rec["result"]}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
