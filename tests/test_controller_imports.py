"""Loading a controller plug-in and hashing its gains imports no numba (#14: a reused compare).

A reused ``compare`` only needs each run's configuration hash; the kernels and numba (~0.8 s of
CPU) load only when a controller is packed for a run. Checked in a fresh interpreter, since this
test process has numba loaded already.
"""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import json, sys
from rafnn_cli.config import known_cases, known_gain_sets, load_case, load_gain_set
from rafnn_cli.provenance import config_hash
from rafnn_cli.runner import CONTROLLER_ORDER, RunRequest, build_controller

case = load_case(known_cases()[0])
hashes = {}
for name in CONTROLLER_ORDER:
    for gain_name in known_gain_sets(name):
        gain_set = load_gain_set(name, gain_name)
        controller = build_controller(gain_set)
        hashes[f"{name}/{gain_name}"] = config_hash(RunRequest(case, gain_set).configuration(controller))
loaded_before = "numba" in sys.modules
build_controller(load_gain_set(name)).kernel(3, 1e-3, 0)  # packing for a run (the default: 3 joints) loads the kernels
print(json.dumps({"hashes": hashes, "numba_before": loaded_before, "numba_after": "numba" in sys.modules}))
"""


def test_gains_and_config_hashes_import_no_numba() -> None:
    answer = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, timeout=300)
    result = json.loads(answer.stdout)
    assert len(result["hashes"]) >= 9  # every shipped gain set of the three built-ins
    assert not result["numba_before"], "loading gains or hashing a configuration imported numba"
    assert result["numba_after"]  # the probe itself is sound: kernel() does load numba
