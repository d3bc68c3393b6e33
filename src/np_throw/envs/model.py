"""The MuJoCo model, built with ``mujoco.MjSpec`` from UR's published data (no downloads).

World frame: x is the throwing direction, z up, the floor at z = 0. The UR5e's planar chain
(shoulder_lift, elbow, wrist_1) turns about +y; base pan, wrist_2 and wrist_3 are fixed and
baked into the link geometry: the wrist_2 -> flange offset (d6) points along the throw axis, the
wrist_1 -> wrist_2 offset (d5) against the tray normal with the paper's wrist (``robot.wrist``
paper: UR wrist_2 = +pi/2) and along it with the flipped one (UR wrist_2 = -pi/2).
A joint angle of 0 points a link along +x; negative angles raise it (UR's convention), and
the tray is level when the three angles sum to zero.

The object moves in the plane (slide x, slide z, hinge y). Collision bits: the environment
(floor, stand) is 1, the robot (links, tray) 2, the object 4; the robot does not collide
with itself, and the floor not with the stand.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from np_throw.envs.config import PLANAR_JOINTS, EnvConfig

ENV_BIT, ROBOT_BIT, OBJECT_BIT = 1, 2, 4
LINK_BODIES = ("upper_arm", "forearm", "wrist")
ARM_GEOMS = ("base_link", "upper_arm_geom", "forearm_geom", "wrist_1_geom", "wrist_2_geom")  # the robot but the tray
CONTACT_FOUND_FORCE = (1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)) | (
    1 << int(mujoco.mjtConDataField.mjCONDATA_FORCE)
)
CONTACT_FOUND = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
REDUCE_NETFORCE = 3


def _rod_inertia(mass: float, length: float, radius: float) -> list[float]:
    """Diagonal inertia of a solid cylinder along x (about its centre)."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12.0
    return [axial, transverse, transverse]


def object_inertia(shape: str, mass: np.ndarray, width: np.ndarray, depth: np.ndarray,
                   height: np.ndarray) -> np.ndarray:
    """Principal inertia [N, 3] of a uniform box (w x d x h) or upright cylinder (diameter w)."""
    if shape == "box":
        ixx = mass * (depth**2 + height**2) / 12.0
        iyy = mass * (width**2 + height**2) / 12.0
        izz = mass * (width**2 + depth**2) / 12.0
    else:
        r = width / 2.0
        ixx = iyy = mass * (3 * r**2 + height**2) / 12.0
        izz = 0.5 * mass * r**2
    return np.stack([ixx, iyy, izz], axis=-1)


def object_geom_size(shape: str, width: np.ndarray, depth: np.ndarray, height: np.ndarray) -> np.ndarray:
    """MuJoCo geom size [N, 3] (half extents for a box; radius, half height for a cylinder)."""
    if shape == "box":
        return np.stack([width / 2, depth / 2, height / 2], axis=-1)
    zeros = np.zeros_like(width)
    return np.stack([width / 2, height / 2, zeros], axis=-1)


def object_aabb(shape: str, width: np.ndarray, depth: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Local bounding box [N, 6] (centre, half sizes) as MuJoCo's geom_aabb holds it."""
    d = width if shape == "cylinder" else depth
    zeros = np.zeros_like(width)
    return np.stack([zeros, zeros, zeros, width / 2, d / 2, height / 2], axis=-1)


def build_spec(cfg: EnvConfig, with_object: bool = True) -> mujoco.MjSpec:
    """Stand, floor, UR5e planar chain with PD actuators, tray, planar object, sensors.

    ``with_object=False`` leaves out the object and the sensors that refer to it (the bare
    arm used by system identification)."""
    r, t, s = cfg.robot, cfg.tray, cfg.sim
    spec = mujoco.MjSpec()
    spec.modelname = "np_throw"
    spec.compiler.degree = False  # all angles in radians
    spec.option.timestep = s.timestep
    spec.option.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[s.integrator]
    spec.option.cone = (
        mujoco.mjtCone.mjCONE_ELLIPTIC if s.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    )
    spec.option.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG,
                          "pgs": mujoco.mjtSolver.mjSOL_PGS}[s.solver]
    spec.option.iterations = s.iterations
    spec.option.tolerance = s.tolerance
    spec.option.impratio = s.impratio
    spec.option.noslip_iterations = s.noslip_iterations
    world = spec.worldbody

    def env_geom(body: mujoco.MjsBody, **kw: object) -> mujoco.MjsGeom:
        return body.add_geom(contype=ENV_BIT, conaffinity=ROBOT_BIT | OBJECT_BIT, **kw)

    def robot_geom(body: mujoco.MjsBody, **kw: object) -> mujoco.MjsGeom:
        return body.add_geom(contype=ROBOT_BIT, conaffinity=ENV_BIT | OBJECT_BIT, **kw)

    env_geom(world, name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[6, 3, 0.1],
             rgba=[0.8, 0.8, 0.8, 1])
    sx, sy = r.stand_size
    env_geom(world, name="stand", type=mujoco.mjtGeom.mjGEOM_BOX,
             size=[sx / 2, sy / 2, r.stand_height / 2], pos=[0, 0, r.stand_height / 2],
             rgba=[0.3, 0.3, 0.35, 1])

    masses = r.link_masses
    rad = r.link_radius
    base = world.add_body(name="base", pos=[0, 0, r.stand_height])
    base.add_geom(name="base_link", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                  size=[rad[0], r.base_height / 2, 0], pos=[0, 0, r.base_height / 2],
                  contype=ROBOT_BIT, conaffinity=OBJECT_BIT, mass=masses[0])

    def add_link(parent: mujoco.MjsBody, name: str, pos: list[float], joint: str,
                 index: int) -> mujoco.MjsBody:
        body = parent.add_body(name=name, pos=pos)
        body.add_joint(name=joint, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                       range=[-r.q_limit[index], r.q_limit[index]], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                       armature=r.armature)
        return body

    upper = add_link(base, "upper_arm", [0, 0, r.base_height], "shoulder_lift", 0)
    upper.mass = masses[1]
    upper.ipos = [r.upper_arm / 2, 0, 0]
    upper.inertia = _rod_inertia(masses[1], r.upper_arm, rad[1])
    upper.explicitinertial = True
    robot_geom(upper, name="upper_arm_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
               fromto=[0, 0, 0, r.upper_arm, 0, 0], size=[rad[1], 0, 0], rgba=[0.6, 0.7, 0.8, 1])

    fore = add_link(upper, "forearm", [r.upper_arm, 0, 0], "elbow", 1)
    fore.mass = masses[2]
    fore.ipos = [r.forearm - 0.15, 0, 0]  # UR: COM 0.15 m from the wrist
    fore.inertia = _rod_inertia(masses[2], r.forearm, rad[2])
    fore.explicitinertial = True
    robot_geom(fore, name="forearm_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
               fromto=[0, 0, 0, r.forearm, 0, 0], size=[rad[2], 0, 0], rgba=[0.6, 0.7, 0.8, 1])

    wrist = add_link(fore, "wrist", [r.forearm, 0, 0], "wrist_1", 2)
    d5, d6 = r.wrist_2_offset * (-1.0 if r.wrist == "paper" else 1.0), r.flange_offset  # d5 along the tray normal
    wrist_mass = masses[3] + masses[4] + masses[5]
    com = (masses[4] * np.array([0, 0, d5]) + masses[5] * np.array([d6, 0, d5])) / wrist_mass
    wrist.mass = wrist_mass
    wrist.ipos = com.tolist()
    wrist.inertia = [wrist_mass * 0.04**2] * 3
    wrist.explicitinertial = True
    robot_geom(wrist, name="wrist_1_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
               fromto=[0, 0, 0, 0, 0, d5], size=[rad[3], 0, 0], rgba=[0.5, 0.6, 0.7, 1])
    robot_geom(wrist, name="wrist_2_geom", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
               fromto=[0, 0, d5, d6, 0, d5], size=[rad[3], 0, 0], rgba=[0.5, 0.6, 0.7, 1])

    tx, ty, tz = t.size
    tray_pos = [d6 + t.offset[0], 0, d5 + t.offset[1] + tz / 2]
    tray = wrist.add_body(name="tray", pos=tray_pos)
    tray.mass = t.mass
    tray.inertia = [t.mass * (ty**2 + tz**2) / 12, t.mass * (tx**2 + tz**2) / 12,
                    t.mass * (tx**2 + ty**2) / 12]
    tray.explicitinertial = True
    robot_geom(tray, name="tray", type=mujoco.mjtGeom.mjGEOM_BOX, size=[tx / 2, ty / 2, tz / 2],
               friction=[t.friction, 0.005, 0.0001], rgba=[0.2, 0.5, 0.3, 1])
    tray.add_site(name="tray_site", pos=[0, 0, tz / 2])

    for i, joint in enumerate(PLANAR_JOINTS):
        act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        # force = ctrl - kp q - kd qd, with ctrl = kp q_ref + kd qd_ref (set each substep);
        # implicitfast integrates the damping term implicitly.
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.gainprm[0] = 1.0
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.biasprm[0] = 0.0
        act.biasprm[1] = -r.stiffness[i]
        act.biasprm[2] = -r.damping[i]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-r.torque_limit[i], r.torque_limit[i]]

    def robot_env_sensor(name: str, env_geom_name: str) -> None:
        sen = spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT)
        sen.objtype = mujoco.mjtObj.mjOBJ_XBODY  # subtree of the upper arm: links and tray
        sen.objname = "upper_arm"
        sen.reftype = mujoco.mjtObj.mjOBJ_GEOM
        sen.refname = env_geom_name
        sen.intprm[0] = CONTACT_FOUND
        sen.intprm[1] = REDUCE_NETFORCE
        sen.intprm[2] = 1

    robot_env_sensor("robot_floor_contact", "floor")
    robot_env_sensor("robot_stand_contact", "stand")

    if not with_object:
        frame_sensors(spec, with_object=False)
        return spec
    # object: planar joints, geometry rewritten per simulation
    o = cfg.object
    w0 = float(np.mean(o.width))
    h0 = float(np.mean(o.height))
    d0 = w0 if o.depth is None else o.depth
    obj = world.add_body(name="object", pos=[0, 0, 0])
    obj.add_joint(name="object_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    obj.add_joint(name="object_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    obj.add_joint(name="object_pitch", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    shape = o.shape
    size = object_geom_size(shape, np.array(w0), np.array(d0), np.array(h0)).tolist()
    m0 = float(np.mean(o.mass))
    obj.mass = m0
    obj.inertia = object_inertia(shape, np.array(m0), np.array(w0), np.array(d0), np.array(h0)).tolist()
    obj.explicitinertial = True
    obj.add_geom(name="object", type=mujoco.mjtGeom.mjGEOM_BOX if shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER,
                 size=size, contype=OBJECT_BIT, conaffinity=ENV_BIT | ROBOT_BIT, priority=1,
                 friction=[float(np.mean(o.mu_s)), 0.005, 0.0001], condim=3, rgba=[0.8, 0.4, 0.1, 1],
                 solref=list(s.solref), solimp=list(s.solimp) + [0.5, 2.0])
    obj.add_site(name="object_site")

    def contact_sensor(name: str, geom1: str, dataspec: int, objtype: mujoco.mjtObj = mujoco.mjtObj.mjOBJ_GEOM) -> None:
        sen = spec.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT)
        sen.objtype = objtype
        sen.objname = geom1
        sen.reftype = mujoco.mjtObj.mjOBJ_GEOM
        sen.refname = "object"
        sen.intprm[0] = dataspec
        sen.intprm[1] = REDUCE_NETFORCE
        sen.intprm[2] = 1

    contact_sensor("tray_contact", "tray", CONTACT_FOUND_FORCE)
    contact_sensor("floor_contact", "floor", CONTACT_FOUND)
    contact_sensor("stand_contact", "stand", CONTACT_FOUND)
    for geom in ARM_GEOMS:  # the object on the arm instead of the tray: not a throw
        contact_sensor(f"arm_contact_{geom}", geom, CONTACT_FOUND)


    frame_sensors(spec, with_object=True)
    return spec


def frame_sensors(spec: mujoco.MjSpec, with_object: bool) -> None:
    """Tray (and object-relative) frame sensors, a light and the side camera."""

    def frame_sensor(name: str, kind: mujoco.mjtSensor, site: str, ref: str | None = None) -> None:
        sen = spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)
        if ref is not None:
            sen.reftype = mujoco.mjtObj.mjOBJ_SITE
            sen.refname = ref

    frame_sensor("tray_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "tray_site")
    frame_sensor("tray_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT, "tray_site")
    frame_sensor("tray_linvel", mujoco.mjtSensor.mjSENS_FRAMELINVEL, "tray_site")
    frame_sensor("tray_angvel", mujoco.mjtSensor.mjSENS_FRAMEANGVEL, "tray_site")
    if with_object:
        frame_sensor("object_rel_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "object_site", "tray_site")
        frame_sensor("object_rel_linvel", mujoco.mjtSensor.mjSENS_FRAMELINVEL, "object_site", "tray_site")
    world = spec.worldbody
    world.add_light(name="light", pos=[1.5, -3, 4], dir=[0, 0.6, -0.8])
    world.add_camera(name="side", pos=[1.6, -5.0, 1.2], xyaxes=[1, 0, 0, 0, 0.2, 1])


@dataclass
class ModelIndex:
    """Addresses in the compiled model, resolved by name once."""

    arm_qpos: np.ndarray  # qpos addresses of the 3 planar joints
    arm_dof: np.ndarray
    obj_qpos: np.ndarray  # x, z, pitch
    obj_dof: np.ndarray
    obj_body: int
    obj_geom: int
    sensors: dict[str, slice]

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndex:
        """Resolve joints, bodies and sensor slices by name."""
        def jq(name: str) -> int:
            return int(model.joint(name).qposadr[0])

        def jd(name: str) -> int:
            return int(model.joint(name).dofadr[0])

        sensors = {}
        for i in range(model.nsensor):
            sen = model.sensor(i)
            adr = int(sen.adr[0])
            sensors[sen.name] = slice(adr, adr + int(sen.dim[0]))
        return cls(
            arm_qpos=np.array([jq(j) for j in PLANAR_JOINTS]),
            arm_dof=np.array([jd(j) for j in PLANAR_JOINTS]),
            obj_qpos=np.array([jq(j) for j in ("object_x", "object_z", "object_pitch")]),
            obj_dof=np.array([jd(j) for j in ("object_x", "object_z", "object_pitch")]),
            obj_body=int(model.body("object").id),
            obj_geom=int(model.geom("object").id),
            sensors=sensors,
        )


def build_model(cfg: EnvConfig, with_object: bool = True) -> mujoco.MjModel:
    """Compile the spec of ``cfg``."""
    return build_spec(cfg, with_object).compile()
