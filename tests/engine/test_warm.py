"""A process warmed up for synthesis (``vsynth.synthesis.warm``, a standing cluster's worker preload): its first
synthesis loads no module and compiles no kernel that the warm-up left out."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

FIRST_SYNTHESIS = """
import json, sys
import numba
from vsynth.jobs import run
from vsynth.model import load_model
from vsynth.synthesis.job import file_job

model = load_model(sys.argv[2])
if sys.argv[1] == "warm":
    from vsynth.synthesis.warm import warm_up
    warm_up()

def kernels():
    return {f"{name}.{k}": len(v.signatures) for name, mod in list(sys.modules.items()) if name.startswith("vsynth")
            for k, v in vars(mod).items() if isinstance(v, numba.core.registry.CPUDispatcher)}

before, modules = kernels(), set(sys.modules)
run(file_job(model, sys.argv[3], labels=sys.argv[4], meshes=False))
after = kernels()
print(json.dumps({"compiled": sorted(k for k, n in after.items() if n > before.get(k, 0)),
                  "imported": sorted(set(sys.modules) - modules)}))
"""


@pytest.fixture(scope="module")
def utterance(tmp_path_factory):
    from test_batch import make_batch_folder

    folder = make_batch_folder(tmp_path_factory.mktemp("warm"), n=1)
    return folder / "s0.wav", folder / "s0.lab"


def _first_synthesis(mode: str, model_path, utterance) -> dict:
    out = subprocess.run([sys.executable, "-c", FIRST_SYNTHESIS, mode, str(model_path), *map(str, utterance)],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_warmed_process_first_synthesis_loads_nothing_new(small_model_path, utterance):
    cold = _first_synthesis("cold", small_model_path, utterance)
    warm = _first_synthesis("warm", small_model_path, utterance)
    # without the warm-up the first synthesis loads its kernels and imports its libraries then ...
    assert len(cold["compiled"]) >= 4 and "scipy.interpolate" in cold["imported"], cold
    # ... with it, nothing is left for the first synthesis to load
    assert warm == {"compiled": [], "imported": []}, warm


def test_a_warm_plugin_loads_the_kernels_in_every_worker_before_any_task():
    from vsynth.cluster import connect, warm_plugin

    def loaded():
        from vsynth.stages import ranking, viterbi

        return len(ranking._dtw_costs_of_lanes.signatures) + len(viterbi._accumulate.signatures)

    with connect("local:2") as runner:
        assert set(runner.client.run(loaded).values()) == {0}
        runner.client.register_plugin(warm_plugin(("vsynth.synthesis.warm",)))
        assert set(runner.client.run(loaded).values()) == {2}
