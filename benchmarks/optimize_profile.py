"""Where a default `pipeline optimize` run's seconds go.

Runs `pipeline optimize DESIGN` with every default under cProfile and prints
one JSON line: the run's seconds (the command's lazy imports and numba's
cache loads included, the CLI module's own import not) and the cumulative seconds of each stage of the optimiser's step:

- ``tracing``: the numba tracer itself (`_trace_population`, `_trace_many`);
- ``planes``: each candidate's triangle planes and block bounds
  (`heightfield_planes`, `block_bounds`), prepared before its tracing;
- ``fabrication``: each candidate's projection onto the fabrication limits
  and its slope and curvature (`FabricationLimits.project`, `.violation`);
- ``checkpoints``: the checkpoint written after every step;
- ``rest``: everything else (imports, decoding, the optimiser's own work).

The names are the same in earlier checkouts, so ``PYTHONPATH=<checkout>
python benchmarks/optimize_profile.py ...`` measures the code of another
commit the same way.

    python benchmarks/optimize_profile.py DESIGN [--out DIR]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path

#: stage -> (file suffix, function name) whose cumulative time it counts
STAGES = {
    "tracing": [("trace/kernel.py", "_trace_population"), ("trace/kernel.py", "_trace_many")],
    "planes": [("trace/grid.py", "heightfield_planes"), ("trace/grid.py", "block_bounds")],
    "fabrication": [("ga/fabrication.py", "project"), ("ga/fabrication.py", "violation")],
    "checkpoints": [("ga/checkpoint.py", "save_checkpoint")],
}


def stage_seconds(stats: pstats.Stats) -> dict:
    """Cumulative seconds per stage, summed over the functions it names."""
    out = {name: 0.0 for name in STAGES}
    for (filename, _, func), (_, _, _, cumulative, _) in stats.stats.items():
        for name, keys in STAGES.items():
            if any(filename.endswith(suffix) and func == fn for suffix, fn in keys):
                out[name] += cumulative
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("design")
    ap.add_argument("--out", help="folder for the run (default: a temporary one)")
    args = ap.parse_args(argv)
    from pipeline.cli.main import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or str(Path(tmp) / "run")
        profile = cProfile.Profile()
        start = time.perf_counter()
        rc = profile.runcall(cli, ["optimize", args.design, "--out", out, "--quiet"])
        total = time.perf_counter() - start
    stages = stage_seconds(pstats.Stats(profile))
    stages["rest"] = total - sum(stages.values())
    print(json.dumps({"design": Path(args.design).stem, "rc": rc, "seconds": round(total, 1),
                      **{k: round(v, 2) for k, v in stages.items()}}))
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
