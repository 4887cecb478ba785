"""The ``run`` job (``dem-run run``): particles poured into the bin (or listed), walls and meshes, for
``solver.duration_s``.

Its spec (recorded in the run file for a resume) is the scene, where it came from and the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from beakplanter.checks import inside_folder
from beakplanter.errors import InputError
from dem_run import assemble, h5md
from dem_run import driver as dv
from dem_run import formats as fmt
from dem_run import materials as mt
from dem_run import scene as sc
from dem_run.engine import Hinge, MeshPart


def scene_path(scene: sc.Scene, name: str, key: str) -> Path:
    """A file a scene names: relative to the scene file's folder only, and refused if it leaves that folder.

    A preset names no files; a path given to a preset with --set is the user's own, relative to the working folder.
    """
    if scene.source.startswith("preset:") or not scene.source or scene.source.startswith("<"):
        return Path(name)
    return inside_folder(name, Path(scene.source).parent, f"{scene.source}: {key}")


def load_meshes(scene: sc.Scene, pa: mt.PairArrays) -> list[MeshPart]:
    """The scene's ``[[meshes]]``: each STL (mm) moved by its ``position_mm``, its material, motion and hinge."""
    meshes = []
    for i, m in enumerate(scene.meshes):
        path = scene_path(scene, m.file, f"meshes[{i}].file")
        verts, tris = fmt.load_stl(path, check_planter=False)
        verts = verts + np.asarray(m.position_mm) * 1e-3
        hinge = None
        if m.hinge_axis:
            hinge = Hinge(point=tuple(1e-3 * np.asarray(m.hinge_point_mm, float)), axis=tuple(m.hinge_axis),
                          angular_velocity=tuple(m.angular_velocity_rad_s))
        meshes.append(MeshPart(verts, tris, pa.index(m.material), np.asarray(m.motion_times_s),
                               np.asarray(m.motion_velocity_m_s), f"mesh_{i}", hinge))
    return meshes


def read_particle_list(scene: sc.Scene) -> fmt.ParticleList:
    """The explicit particle list the scene's ``particles.file`` names."""
    path = scene_path(scene, scene.particles.file, "particles.file")
    if not path.is_file():
        raise InputError(f"{scene.source}: particles.file = {scene.particles.file!r}: no such file ({path})")
    return fmt.read_particle_list(path)


def build(scene: sc.Scene, seed: int, threads: int | None = None) -> dv.Built:
    """Setup, engine and protocol of ``dem-run run``: particles inserted in the bin (or listed), walls, meshes."""
    rng = np.random.default_rng(seed)
    if scene.particles.file:
        listed = read_particle_list(scene)
        parts = dict(template=listed.template, scale=listed.scale, quat=listed.quat)
        pos = listed.pos
        top = float(np.max(pos[:, 2] + assemble.template_bounds()[parts["template"]] * parts["scale"]))
    else:
        parts = assemble.draw_particles(scene, rng)
        pos, top = assemble.insert_particles(scene, parts, rng)
    setup = assemble.bin_setup(scene, top_z=top + scene.particles.radius_range_m[1])
    if scene.particles.file:  # the time step comes from the smallest listed radius
        r_min = float(parts["scale"].min())
        setup.rayleigh = mt.time_step(r_min, scene.material(scene.particles.material), scene.solver.dt_fraction,
                                      scene.solver.max_dt_fraction)
        setup.box_hi[2] = max(setup.box_hi[2], top + 4 * float(parts["scale"].max()))
    setup.meshes = load_meshes(scene, setup.pairs)
    if setup.meshes:
        top = max(float(m.vertices[:, 2].max()) for m in setup.meshes)
        setup.box_hi[2] = max(setup.box_hi[2], top)
    setup.sleep = scene.solver.sleep
    eng = assemble.make_engine(setup, dict(pos=pos, quat=parts["quat"], template=parts["template"],
                                           scale=parts["scale"]), threads, sleep=setup.sleep)
    n_steps = int(math.ceil(scene.solver.duration_s / setup.rayleigh.dt_s))
    return dv.Built(setup, eng, dv.FixedDuration(n_steps), assemble.run_parameters(setup, seed))


def _rebuild(spec: dict, threads: int | None) -> dv.Built:
    return build(sc.from_dict(spec["scene"], spec.get("source", "<resumed run>")), int(spec["seed"]), threads)


JOB = dv.Job("run", h5md.RUN_SCHEMA, _rebuild)


def run_scene(scene_ref: str, out: str, *, seed: int = 0, threads: int | None = None, overrides=(),
              provenance: dict, progress: Callable | None = None) -> dv.RunResult:
    """Run the scene ``scene_ref`` (a file or a preset, with ``section.key=value`` overrides) into ``out``."""
    scene = sc.load(scene_ref, list(overrides))
    spec = {"scene": scene.to_dict(), "source": scene.source, "seed": seed}
    return dv.start(out, JOB, spec, build(scene, seed, threads), provenance=provenance, progress=progress)
