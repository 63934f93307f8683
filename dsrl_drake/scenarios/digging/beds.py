"""Gravel beds: settled pebble states, stored as npz, that every rollout starts from.

A :class:`Bed` is made by :func:`settle_bed` (pebbles dropped on a jittered grid,
seeded, simulated with the arm locked at its start pose until at rest) and stored
as ``data/digging/beds/bed_<seed>.npz``; rollouts start from a stored bed (no
rollout spends time letting gravel fall).
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, DiagramBuilder

from dsrl_drake.core.checks import check_int
from dsrl_drake.core.io import load_npz, write_npz
from dsrl_drake.evaluation.digging import surface_profile
from dsrl_drake.resources import resolve_path
from dsrl_drake.scenarios.digging.config import DiggingConfig, as_digging_config
from dsrl_drake.scenarios.digging.scene import Scene, add_scene, solve_tool_pose
from dsrl_drake.scenarios.models import GRAVEL_BOX_INNER, GRAVEL_BOX_POSITION, make_control_plant

__all__ = ["Bed", "bed_surface", "bed_surface_profile", "load_beds", "settle_bed"]


@dataclass
class Bed:
    """A settled gravel bed (the pebbles' positions and velocities in the plant's order).

    Attributes
    ----------
    q, v : arrays
        ``plant.GetPositions/GetVelocities(context, gravel)`` of the settled bed.
    joint : str
    count : int
    radii : array (count,)
        Pebble radii the bed was settled with (checked against the config).
    seed : int
    settle_time : float
        Simulated time until settled (s).
    surface : float
        Mean bed surface height above the box floor (m) (:func:`bed_surface`).
    name : str
    """

    q: np.ndarray
    v: np.ndarray
    joint: str
    count: int
    radii: np.ndarray
    seed: int = 0
    settle_time: float = 0.0
    surface: float = 0.0
    name: str = ""

    def check(self, cfg: DiggingConfig) -> None:
        """``ValueError`` if the bed was not settled for ``cfg``'s pebbles."""
        g = cfg.gravel
        radii = g.sizes()[0]
        if (self.joint, self.count) != (g.joint, g.count) or self.radii.shape != radii.shape \
                or not np.allclose(self.radii, radii, rtol=0, atol=1e-12):
            raise ValueError(f"bed {self.name!r} holds {self.count} {self.joint} pebbles (mean "
                             f"radius {np.mean(self.radii):.4f}); the config has {g.count} "
                             f"{g.joint} pebbles (mean radius {g.radius}, spread "
                             f"{g.radius_spread}, seed {g.radius_seed})")

    def save(self, path: str | os.PathLike) -> Path:
        """Write the bed as an ``.npz`` (atomically, parent folders made); returns the path."""
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        return write_npz(path, q=self.q, v=self.v, joint=np.array(self.joint),
                         count=np.array(self.count), radii=np.asarray(self.radii),
                         seed=np.array(self.seed), settle_time=np.array(self.settle_time),
                         surface=np.array(self.surface))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Bed:
        """Read a bed file (``FileNotFoundError`` / ``ValueError`` naming it)."""
        path = Path(path)
        d = load_npz(path, what="bed", require=("q", "v", "joint", "count", "radii"))
        return cls(q=d["q"], v=d["v"], joint=str(d["joint"]), count=int(d["count"]),
                   radii=d["radii"], seed=int(d["seed"]) if "seed" in d else 0,
                   settle_time=float(d["settle_time"]) if "settle_time" in d else 0.0,
                   surface=float(d["surface"]) if "surface" in d else 0.0, name=path.stem)

    def centres(self, cfg: DiggingConfig | None = None) -> np.ndarray:
        """Pebble centres (count, 3) in world (m), read from :attr:`q` (no plant built).

        ``planar`` pebbles: each joint's ``[x, y, theta]`` lies in the vertical plane
        ``y = planes[i % n_planes]`` of ``cfg.gravel`` (its x along world x, its y up);
        ``free`` pebbles: 7 positions per body, the translation last.
        """
        q = np.asarray(self.q, dtype=float)
        per = {"planar": 3, "free": 7}.get(self.joint)
        if per is None:
            raise ValueError(f"bed {self.name!r}: unknown pebble joint {self.joint!r}")
        if q.shape != (per * self.count,):
            raise ValueError(f"bed {self.name!r}: q has shape {q.shape}, {self.count} "
                             f"{self.joint} pebbles need ({per * self.count},)")
        if cfg is not None:
            cfg = as_digging_config(cfg)
            self.check(cfg)
        if self.joint == "planar":
            if cfg is None:
                raise ValueError("planar pebbles need the scene config (their planes' y)")
            planes = np.asarray(cfg.gravel.planes, dtype=float)
            xyz = q.reshape(self.count, 3)
            y = planes[np.arange(self.count) % planes.size]
            return np.column_stack([xyz[:, 0], y, xyz[:, 1]])
        return q.reshape(self.count, 7)[:, 4:].copy()

    def digest(self) -> str:
        """Short hash of the state (to tell beds apart in logs)."""
        return hashlib.sha1(np.concatenate([self.q, self.v]).tobytes()).hexdigest()[:10]


def load_beds(paths: Sequence[str | os.PathLike], cfg: DiggingConfig | None = None
              ) -> list[Bed]:
    """Load beds (paths by :func:`~dsrl_drake.resources.resolve_path`; a scene YAML's own
    relative paths were made absolute when it was loaded), checked against ``cfg``."""
    beds = []
    for p in paths:
        bed = Bed.load(resolve_path(p))
        if cfg is not None:
            bed.check(cfg)
        beds.append(bed)
    return beds


def _pebble_centres(scene: Scene, context: Context) -> np.ndarray:
    plant = scene.plant
    return np.array([plant.EvalBodyPoseInWorld(context, b).translation()
                     for b in scene.pebbles]).reshape(-1, 3)


def bed_surface(centres: np.ndarray, radii, bin_width: float | None = None) -> float:
    """Mean surface height of a bed above the box floor (m).

    The box length is cut into bins of ``bin_width`` (default 2 mean radii); the
    surface of a bin is its highest pebble top ``z + r``; the mean over the bins
    (empty bins count 0) is returned
    (:func:`~dsrl_drake.evaluation.digging.surface_profile` over the gravel box).
    """
    return float(np.mean(_box_profile(centres, radii, bin_width)[1]))


def _box_profile(centres, radii, bin_width):
    return surface_profile(centres, radii, x_min=GRAVEL_BOX_POSITION[0] - GRAVEL_BOX_INNER[0] / 2,
                           length=GRAVEL_BOX_INNER[0], floor_z=GRAVEL_BOX_POSITION[2],
                           bin_width=bin_width)


def bed_surface_profile(bed: Bed, cfg: DiggingConfig | None = None,
                        bin_width: float | None = None) -> dict[str, Any]:
    """The surface of ``bed`` along the gravel box, in world heights (no plant built).

    Returns ``{"edges": (n_bins + 1,) x (m), "heights": (n_bins,) world z of the surface
    (m), "floor_z": box floor (m)}``
    (:func:`~dsrl_drake.evaluation.digging.surface_profile`; the pebble centres from
    :meth:`Bed.centres`).
    """
    edges, tops = _box_profile(bed.centres(cfg), bed.radii, bin_width)
    floor = float(GRAVEL_BOX_POSITION[2])
    return {"edges": edges, "heights": tops + floor, "floor_z": floor}


def _spawn_positions(cfg: DiggingConfig, rng: np.random.Generator) -> np.ndarray:
    """Jittered drop grid (count, 3) filling the box from the floor up."""
    g = cfg.gravel
    r, gap = g.max_radius, g.spawn_gap
    pitch = 2 * r + gap
    bx, by, bz = GRAVEL_BOX_POSITION
    L, W, _ = GRAVEL_BOX_INNER
    xs = np.arange(bx - L / 2 + r + gap, bx + L / 2 - r - gap + 1e-9, pitch)
    if g.joint == "planar":
        cols = [(x, y) for x in xs for y in g.planes]
    else:
        ys = np.arange(by - W / 2 + r + gap, by + W / 2 - r - gap + 1e-9, pitch)
        cols = [(x, y) for x in xs for y in ys]
    out = np.empty((g.count, 3))
    for i in range(g.count):
        layer, c = divmod(i, len(cols))
        x, y = cols[c]
        z = bz + r + gap + layer * pitch
        jit = rng.uniform(-g.spawn_jitter, g.spawn_jitter, size=3)
        jit[2] = abs(jit[2])
        if g.joint == "planar":
            jit[1] = 0.0
        # Alternate rows shift by half a pitch so the grid does not stack in columns.
        out[i] = [x + (0.5 * pitch if layer % 2 else 0.0) * (x + pitch < bx + L / 2 - r)
                  + jit[0], y + jit[1], z + jit[2]]
    return out


def _set_pebble_positions(scene: Scene, context: Context, centres: np.ndarray,
                          rng: np.random.Generator) -> None:
    plant = scene.plant
    for body, p in zip(scene.pebbles, centres):
        if scene.plant.HasJointNamed(f"{body.name()}_joint", scene.gravel):
            joint = plant.GetJointByName(f"{body.name()}_joint", scene.gravel)
            joint.set_translation(context, [p[0], p[2]])
            joint.set_rotation(context, float(rng.uniform(-np.pi, np.pi)))
        else:
            from pydrake.math import RollPitchYaw

            rpy = RollPitchYaw(*rng.uniform(-np.pi, np.pi, size=3))
            plant.SetFreeBodyPose(context, body, RigidTransform(rpy, p))


def settle_bed(cfg: DiggingConfig | Mapping | str | os.PathLike | None = None, seed: int = 0,
               *, verbose: bool = False) -> Bed:
    """Drop the pebbles on a seeded jittered grid and simulate until the bed is at rest.

    The arm is locked at ``q_start`` (the blade above the bed). Settled when every
    pebble is slower than ``gravel.settle_speed`` (checked every 0.1 s after 0.5 s) or
    at ``gravel.settle_time``. Returns the :class:`Bed` (positions, velocities,
    measured surface height).
    """
    cfg = as_digging_config(cfg)
    seed = check_int("seed", seed, minimum=0)
    rng = np.random.default_rng(seed)
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pc = scene.plant.GetMyMutableContextFromRoot(ctx)
    cplant, ch = make_control_plant()
    q_start = solve_tool_pose(cplant, ch.tool_frame, cfg.episode.start)
    scene.plant.SetPositions(pc, scene.models.iiwa, q_start)
    for i in range(1, 8):
        scene.plant.GetJointByName(f"iiwa_joint_{i}", scene.models.iiwa).Lock(pc)
    _set_pebble_positions(scene, pc, _spawn_positions(cfg, rng), rng)
    sim.Initialize()
    g = cfg.gravel
    t_wall = time.perf_counter()
    t = 0.0
    while t < g.settle_time - 1e-9:
        t = min(t + 0.1, g.settle_time)
        sim.AdvanceTo(t)
        v = scene.plant.GetVelocities(pc, scene.gravel)
        speed = _max_pebble_speed(v, g.joint)
        if verbose:
            print(f"  settle seed {seed}: t = {t:.1f} s, max speed {speed:.4f} m/s")
        if t >= 0.5 and speed < g.settle_speed:
            break
    centres = _pebble_centres(scene, pc)
    bed = Bed(q=scene.plant.GetPositions(pc, scene.gravel).copy(),
              v=scene.plant.GetVelocities(pc, scene.gravel).copy(), joint=g.joint,
              count=g.count, radii=g.sizes()[0], seed=seed, settle_time=t,
              surface=bed_surface(centres, g.sizes()[0]), name=f"bed_{seed}")
    if verbose:
        print(f"  settled in {t:.1f} s sim ({time.perf_counter() - t_wall:.1f} s wall), "
              f"surface {bed.surface:.4f} m")
    return bed


def _max_pebble_speed(v: np.ndarray, joint: str) -> float:
    if v.size == 0:
        return 0.0
    if joint == "planar":
        lin = v.reshape(-1, 3)[:, :2]
    else:
        lin = v.reshape(-1, 6)[:, 3:]
    return float(np.max(np.linalg.norm(lin, axis=1)))
