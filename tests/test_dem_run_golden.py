"""Golden-force regression: the forces and torques of a small scene after a fixed number of steps, against a file.

A dozen single, double and triple clumps of the paper's soil fall, spinning and converging, onto a steel floor
while a two-triangle steel plate comes down on them: pair, plane and mesh contacts, JKR attraction, sliding and
rolling friction all act by the last step. Two solver settings are stored: the defaults
(semi-implicit Euler, EDEM JKR, EDEM friction limit and rolling rule) and the alternatives (velocity Verlet,
hysteretic JKR, Thornton's limit, relative rolling). The file holds every body's force and torque of the last
force evaluation, the positions, and the totals on the plate and the floor (``tests/golden/dem_forces.json``).

Any change to the physics or the kernels' arithmetic beyond round-off fails here. When a change is intended,
rewrite the file with ``pytest tests/test_dem_run_golden.py --regen-golden`` and say why in the commit.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from dem_run import clumps
from dem_run import materials as mt
from dem_run.engine import Engine, EngineConfig, PairTable

GOLDEN = Path(__file__).parent / "golden" / "dem_forces.json"
SCHEMA = "tests.golden.dem_forces/1"
STEPS = 300
CASES = {
    "euler-edem": dict(integrator="euler", contact="edem-jkr", friction_limit="edem", rolling="edem"),
    "verlet-alternatives": dict(integrator="verlet", contact="jkr-hysteretic", friction_limit="thornton",
                                rolling="relative"),
}
#: relative to the largest entry of each array: far above round-off drift over 300 steps, far below any change
#: of a law or a coefficient
TOLERANCE = 1e-8


def golden_scene(case: str) -> Engine:
    """The scene, built from formulas only (no random numbers), for one solver setting of CASES."""
    arrays = mt.pair_arrays(list(mt.TABLE3_MATERIALS), list(mt.TABLE3_INTERACTIONS))
    soil, steel = arrays.index("soil"), arrays.index("steel")
    pairs = PairTable.from_materials(density=arrays.density, **arrays.as_kwargs())
    nb = 12
    pos, quat, vel, omega, tid, scale = [], [], [], [], [], []
    for b in range(nb):
        i, j, k = b % 3, (b // 3) % 2, b // 6
        p = np.array([(i - 1) * 4e-3, (j - 0.5) * 4e-3, 2.2e-3 + k * 4e-3])
        u = np.array([1.0, b % 2, (b % 3) - 0.5])
        u /= np.linalg.norm(u)
        a = 0.7 * b
        pos.append(p)
        quat.append([math.cos(a / 2), *(math.sin(a / 2) * u)])
        vel.append(-60.0 * (p - [0.0, 0.0, 4.2e-3]) + [0.0, 0.0, -0.2])
        omega.append([10.0 * ((b % 3) - 1), 5.0, -7.0 + b])
        tid.append(b % 3)
        scale.append(1.0e-3 + 0.05e-3 * ((7 * b) % 5))
    r_min = min(scale)
    dt = 0.2 * mt.rayleigh_step(r_min, 2760.0, 1.5e6, 0.35)
    plate = (np.array([[-8e-3, -6e-3, 0.0], [8e-3, -6e-3, 0.0], [8e-3, 6e-3, 0.0], [-8e-3, 6e-3, 0.0]]),
             np.array([[0, 2, 1], [0, 3, 2]]))
    # the plate starts clear of the clumps and stops at 5.9 mm, on the settling top layer
    verts = plate[0] + [0.0, 0.0, 8.0e-3]
    t_stop = 2.1e-3 / 0.35
    cfg = EngineConfig(dt=dt, domain_lo=(-0.05, -0.05, -0.01), domain_hi=(0.05, 0.05, 0.05), watch_overlap=0.5,
                       **CASES[case])
    return Engine(cfg, pairs, body_pos=np.array(pos), body_quat=np.array(quat), body_vel=np.array(vel),
                  body_omega=np.array(omega), body_template=np.array(tid), body_scale=np.array(scale),
                  templates=[clumps.template(n) for n in clumps.TEMPLATE_NAMES],
                  body_material=np.full(nb, soil),
                  planes=[((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), steel)],
                  meshes=[(verts, plate[1], steel, [0.0, t_stop, t_stop], [[0, 0, -0.35], [0, 0, -0.35], [0, 0, 0]])])


def record(eng: Engine) -> dict:
    """Forces and torques of the last force evaluation in the caller's body order, positions, wall totals."""
    st = eng.get_state()
    order = np.argsort(st["body_id"])  # internal row of each caller id
    return {
        "force_N": st["F"][order].tolist(),
        "torque_N_m": st["T"][order].tolist(),
        "position_m": eng.bodies()["pos"].tolist(),
        "mesh_force_N": eng.mesh_force(0).tolist(),
        "mesh_torque_N_m": eng.mesh_torque(0).tolist(),
        "floor_force_N": eng.wall_force(0).tolist(),
    }


def _dump(data: dict) -> str:
    """JSON with every vector on one line (floats as Python writes them: they read back exactly)."""
    text = json.dumps(data, indent=1)
    def one_line(m):
        return "[" + ", ".join(x.strip() for x in m.group(1).split(",")) + "]"

    return re.sub(r"\[\s+([-0-9.e+,\s]+?)\s+\]", one_line, text) + "\n"


def run_case(case: str) -> tuple[dict, Engine]:
    eng = golden_scene(case)
    eng.run(STEPS)
    return record(eng), eng


@pytest.mark.parametrize("case", sorted(CASES))
def test_forces_match_the_golden_file(case, regen_golden):
    got, eng = run_case(case)
    # the scene exercises what it claims to: pair contacts, the floor and the plate all carry load at the end
    pairs, _ = eng.contact_pairs()
    assert len(pairs) >= 5
    assert abs(got["mesh_force_N"][2]) > 0 and abs(got["floor_force_N"][2]) > 0
    if regen_golden:
        data = json.loads(GOLDEN.read_text()) if GOLDEN.is_file() else {}
        data.update(schema=SCHEMA, steps=STEPS, about=__doc__.split("\n\n")[0].replace("\n", " "))
        data.setdefault("cases", {})[case] = dict(settings=CASES[case], **got)
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(_dump(data))
        pytest.skip(f"{GOLDEN.name}: case {case} rewritten")
    assert GOLDEN.is_file(), f"{GOLDEN} is missing; make it with --regen-golden"
    data = json.loads(GOLDEN.read_text())
    assert data["schema"] == SCHEMA and data["steps"] == STEPS
    ref = data["cases"][case]
    assert ref["settings"] == CASES[case]
    for key, value in got.items():
        want = np.asarray(ref[key])
        scale = float(np.max(np.abs(want))) or 1.0
        np.testing.assert_allclose(value, want, rtol=0, atol=TOLERANCE * scale, err_msg=f"{case}: {key}")
