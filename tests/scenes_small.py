"""The small channel scene the runner, CLI, output and actuation tests share.

A thick short cilium (T = 0.05, L = 0.3) in a periodic unit channel on a 32 x 32 mesh
(h = 0.031 < T / 1.5), rotating force: a few adaptive steps take seconds. Each test file
changes the sections it needs (its end time, outputs, tracking, actuation).
"""

import json

_BASE = {
    "scene": {"name": "small"},
    "domain": {"kind": "channel", "width": 1.0, "height": 1.0},
    "mesh": {"n": [32, 32]},
    "fluid": {"viscosity": 1.0},
    "cilium": [{"x": 0.5, "length": 0.3, "thickness": 0.05, "modulus": 1e4,
                "cells_across": 2}],
    "actuation": {"type": "rotating", "f0": 4e3, "omega": 3.0},
}


def small_scene(**sections) -> dict:
    """A fresh copy of the small scene with whole sections replaced or added (``time=``,
    ``output=``, ``tracking=``, ...; ``cilium0=`` updates keys of the first cilium)."""
    sc = json.loads(json.dumps(_BASE))
    c0 = sections.pop("cilium0", None)
    if c0:
        sc["cilium"][0].update(c0)
    sc.update(json.loads(json.dumps(sections)))
    return sc
