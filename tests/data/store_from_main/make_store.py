"""Writes tests/data/store_from_main/results.sqlite with the code of main (run with main's src first
on the path): a synthetic study with neighbour seeding, stopped in the middle of the seeding pass."""
import shutil, sys
from pathlib import Path
import stiffopt
from stiffopt.study import run_study, study_from_dict
from stiffopt.study.evaluate import synthetic_evaluator
print(stiffopt.__file__, stiffopt.__version__)
CFG = {
    "name": "from-main", "seed": 5,
    "process": {"tolerance": {"type": "cylinder", "radius": 5e-4, "length": 5e-3},
                "wrench": {"type": "fixed", "force": [0, 0, -50]}},
    "metrics": ["tolerance", "axial_compliance"],
    "compare": "optimise",
    "neighbour_seeding": {"enabled": True, "radius": 0.25, "max_neighbours": 2},
    "targets": [{"type": "workpiece", "holes": {"count": 2, "spacing": 0.01},
                 "positions": {"x": {"start": 0.5, "stop": 1.0, "step": 0.1}, "y": 0.0},
                 "orientations": [{"name": "h", "xyz": [0, 0, 0.1]}]}],
}
out = Path(sys.argv[1])
shutil.rmtree(out, ignore_errors=True)
seen = []
class Stop(Exception):
    pass
def stop(results):
    seen.extend(results)
    if len(seen) >= 12 + 4:   # all 12 first-pass targets, then 4 seeded ones
        raise Stop
try:
    run_study(study_from_dict(CFG), out, workers=1, evaluator=synthetic_evaluator, progress=False,
              chunk_size=2, on_results=stop)
except Stop:
    pass
print(len(seen))
