"""The load on the linkage, on the test preset's bed and full 80 mm stroke (slow): valves opened further into the
bed push more soil aside, so the torque about their hinges grows with the opening angle, and nothing leaves the
bin."""

import math

import numpy as np
import pytest

from dem_run import h5md
from dem_run import metrics as mx
from dem_run.cli import cli
from planter_mesh.cli import cli as mesh_cli
from tests.helpers import invoke


@pytest.mark.slow
def test_hinge_torque_grows_with_the_opening(tmp_path):
    """Valves opened to 16 degrees against valves opened to 2, at the same angular speed (so the first 2 degrees
    are the same motion): the largest torque about the hinges while turning past 8 degrees exceeds the largest
    while turning the first 2."""
    bed = tmp_path / "bed.h5"
    # the test preset's coarse clumps can jam past its 0.75 r overlap watch while the bed settles (it depends on
    # round-off: the same bed builds from a shell); the bed is only the soil this check pushes against
    code, _, err = invoke(cli, "dem-run", ["-q", "bed", "test", "-o", str(bed), "--set", "solver.watch_overlap=0.9"])
    assert code == 0, err
    code, _, err = invoke(mesh_cli, "planter-mesh", ["--conventional", "--max-edge", "12", "-o",
                                                     str(tmp_path / "p.stl"), "--valves", str(tmp_path / "v")])
    assert code == 0, err
    during = {}
    for deg in (2.0, 16.0):
        out = tmp_path / f"open{deg:g}.h5"
        sets = ["penetration.valves=open-at-depth", f"penetration.valve_open_angle_deg={deg}",
                f"penetration.valve_open_time_s={0.05 * deg / 10.0}", "penetration.valve_close=never"]
        args = ["-q", "penetrate", str(bed), str(tmp_path / "p.stl"), "--valves", str(tmp_path / "v"),
                "--no-offset", "-o", str(out)]
        for s in sets:
            args += ["--set", s]
        code, _, err = invoke(cli, "dem-run", args)
        assert code == 0, err
        data = h5md.open_run(out)
        tau = []
        for name in ("valve_a", "valve_b"):
            axis = np.asarray(data.parameters["valves"]["hinges"][name]["axis"])
            _, _, ang = data.observables[f"{name}_angle"]
            t = np.abs(data.observables[f"{name}_torque"][2] @ axis)
            lo = math.radians(8.0) if deg > 8.0 else 0.0
            turning = (ang > lo) & (ang < math.radians(deg) - 1e-9)
            tau.append(float(np.max(t[turning])) if np.any(turning) else 0.0)
        during[deg] = max(tau)
        assert mx.compute(out)[0].extra["particles_lost"] == 0
    assert during[16.0] > during[2.0] > 0.0
