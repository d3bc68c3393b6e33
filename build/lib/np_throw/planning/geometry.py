"""Kinematic checks on the throwing model: tray-site (end-effector) speed of a joint trajectory
and the clearance of tray, object and arm to the stand and the floor.

Both use the same MuJoCo model as the simulation (``np_throw.envs.model.build_model``), posed
sample by sample: the arm at the commanded joint angles, the object at its simulated pose.
Distances are MuJoCo's signed ``mj_geomDistance`` (negative: penetration).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from np_throw.envs.config import EnvConfig
from np_throw.envs.model import ModelIndex, build_model, object_aabb, object_geom_size

ENV_GEOMS = ("stand", "floor")
OBJECT_GEOM = "object"
DIST_MAX = 1.0  # m; distances beyond this are reported as this (nothing is near)


@dataclass
class ClearanceTrace:
    """Least distance over the checked pairs per sample, and where it occurs."""

    time: np.ndarray  # [T] s
    distance: np.ndarray  # [T] m, least signed distance over all pairs at each sample
    pair: list[str]  # [T] "geom-env" of the least distance

    def min(self) -> tuple[float, float, str]:
        """(least distance, its time, its pair)."""
        k = int(np.argmin(self.distance))
        return float(self.distance[k]), float(self.time[k]), self.pair[k]


class ThrowGeometry:
    """Posable copy of the throwing model for speed and clearance checks.

    Args:
        cfg: the environment config of the simulation.
        geoms: robot / object geom names checked against the stand and the floor.
    """

    def __init__(self, cfg: EnvConfig, geoms: list[str]):
        self.cfg = cfg
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        self.idx = ModelIndex.of(self.model)
        names = {self.model.geom(i).name for i in range(self.model.ngeom)}
        unknown = [g for g in geoms if g not in names]
        if unknown:
            raise ValueError(f"plan.clearance_pairs: unknown geoms {unknown} (model has {sorted(names)})")
        self.geoms = list(geoms)
        self._site = int(self.model.site("tray_site").id)
        self._gid = {g: int(self.model.geom(g).id) for g in self.geoms + list(ENV_GEOMS)}

    def set_object(self, width: float, height: float) -> None:
        """Size the object geom (box depth = width unless ``object.depth`` is set)."""
        o, g = self.cfg.object, self.idx.obj_geom
        w, h = np.array([width]), np.array([height])
        d = w if o.depth is None else np.array([o.depth])
        self.model.geom_size[g] = object_geom_size(o.shape, w, d, h)[0]
        aabb = object_aabb(o.shape, w, d, h)[0]
        self.model.geom_aabb[g] = aabb
        self.model.geom_rbound[g] = float(np.linalg.norm(aabb[3:]))

    def _pose(self, q: np.ndarray, obj: np.ndarray | None) -> None:
        d = self.data
        d.qpos[self.idx.arm_qpos] = q
        d.qpos[self.idx.obj_qpos] = obj if obj is not None else (0.0, -10.0, 0.0)
        mujoco.mj_kinematics(self.model, d)

    def ee_speed(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Tray-site linear speed [T] (m/s) for planar joints q, qd [T, 3]."""
        m, d = self.model, self.data
        jac = np.zeros((3, m.nv))
        out = np.empty(len(q))
        dof = self.idx.arm_dof
        for k in range(len(q)):
            self._pose(q[k], None)
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, jac, None, self._site)
            out[k] = np.linalg.norm(jac[:, dof] @ qd[k])
        return out

    def tray_position(self, q: np.ndarray) -> np.ndarray:
        """Tray-site world position [T, 3] for planar joints q [T, 3]."""
        out = np.empty((len(q), 3))
        for k in range(len(q)):
            self._pose(q[k], None)
            out[k] = self.data.site_xpos[self._site]
        return out

    def clearance(self, time: np.ndarray, q: np.ndarray, obj: np.ndarray | None = None,
                  object_until: float = np.inf) -> ClearanceTrace:
        """Least distance of the checked geoms to the stand and floor at each sample.

        time [T], q [T, 3] planar joints, obj [T, 3] object x, z, pitch (None: the object is
        left out); the object counts only for samples with ``time < object_until`` (while on
        the tray: after the release it is meant to fly and land).
        """
        m, d = self.model, self.data
        dist = np.full(len(time), DIST_MAX)
        pair = [""] * len(time)
        for k in range(len(time)):
            with_obj = obj is not None and time[k] < object_until
            self._pose(q[k], obj[k] if with_obj else None)
            for g in self.geoms:
                if g == OBJECT_GEOM and not with_obj:
                    continue
                for e in ENV_GEOMS:
                    v = mujoco.mj_geomDistance(m, d, self._gid[g], self._gid[e], DIST_MAX, None)
                    if v < dist[k]:
                        dist[k], pair[k] = v, f"{g}-{e}"
        return ClearanceTrace(time=np.asarray(time, dtype=np.float64), distance=dist, pair=pair)
