"""Smoke test of benchmarks/scale_rounds.py on two tiny sizes.

What can fail: every size must run every round (a size skipped or run twice would bias the
ratio), the rounds must alternate the order, the per-round ratio must be taken against the first
size, and the JSON must hold the provenance and the kernels alone.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "scale_rounds.py"


def _load_script():
    sys.path.insert(0, str(SCRIPT.parent))
    spec = importlib.util.spec_from_file_location("scale_rounds", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


sr = _load_script()


def test_rounds_alternate_and_cover_every_size():
    sims = sr.simulations([150, 400], phi=0.267, warmup=5)
    order = []
    for n, sim in sims.items():
        run = sim.run
        sim.run = lambda steps, n=n, run=run: (order.append(n), run(steps))
    rate, busy = sr.rounds(sims, steps=5, count=3, busy_s=0.01, max_busy=1.0)
    assert order == [150, 400, 400, 150, 150, 400]
    assert [len(r) for r in rate.values()] == [3, 3] and len(busy) == 3
    assert all(s.state.step == 5 + 15 for s in sims.values())
    out = sr.report(sims, rate)
    ratio = np.asarray(rate[400]) / np.asarray(rate[150])
    assert out["400"]["ratio_to_first"]["median"] == np.median(ratio)
    assert out["150"]["bodies"] == sims[150].state.n


def test_command_line_writes_json(tmp_path):
    path = tmp_path / "scale.json"
    assert sr.main(["--n", "150", "300", "--rounds", "2", "--steps", "5", "--warmup", "5",
                    "--threads", "1", "--json", str(path)]) == 0
    out = json.loads(path.read_text())
    assert set(out["sizes"]) == {"150", "300"} and out["rounds"] == 2
    assert out["git_head"] and "scale_rounds.py" in out["command"]
    for s in out["sizes"].values():
        assert len(s["rounds"]) == 2 and all(r > 0 for r in s["rounds"])
        assert set(s["kernel_ns_per_body"]) == {"forces", "kick", "list_build"}
