"""Build the ODD robot as a MuJoCo model from :class:`~odd_gym.params.RobotParams` (``mujoco.MjSpec``, no XML).

Kinematic tree (names are API; :class:`odd_gym.model.ModelIndex` resolves them)::

    world
    |- floor (plane), lights
    `- platform            free joint ``root``; frame origin = B (on the wheel axis, midway between L and R)
       |- sites B, imu; camera ``track``; platform plate, pinion
       |- payload          (welded) payload box, mass/inertia from params
       |- left_group       slide ``slide_left``  along +B_y, frame origin = L (on the wheel axis)
       |  |- carrier1      slide ``susp1`` along +B_z (q > 0: hub moves up = compression)
       |  |  |- hub1       hinge ``wheel1`` about +B_y (q > 0 rolls the robot forward), motor ``motor1``
       |  |  `- ...        contact elements of the chosen contact model (see contact_virtual / contact_rollers)
       |  `- carrier2 ...
       `- right_group      slide ``slide_right`` along -B_y, frame origin = R; carriers 3, 4

The slide coordinates are the outward displacement of each group from ``d_init / 2``, so
``d = d_init + q_slide_left + q_slide_right``; the joint equality ``centering`` (the rack and pinion)
forces ``q_slide_left = q_slide_right`` so B stays at the midpoint of L and R.

Mass bookkeeping (total = ``params.total_mass``): platform plate ``platform_mass`` (at the plate, just
under the payload), payload ``payload_mass`` (box at ``payload_com_height``, ``payload_inertia``), each group
``group_mass`` at ``group_com_height`` above its centre, each wheel ``wheel_mass`` split between the carrier
(10 %), the hub and the contact elements; the wheel inertia about the axle (hub + contact elements, before
the motor's reflected rotor inertia, which is the hinge armature) is ``wheel_inertia``.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from odd_gym.conventions import MOTOR_NAMES, N_WHEELS, WHEEL_NAMES, wheel_lateral_offsets
from odd_gym.model import contact_rollers, contact_virtual
from odd_gym.model._geometry import (
    CARRIER_MASS_FRACTION,
    look_at_quat,
    payload_box_size,
    quat_z_to,
    suspension_springref,
)
from odd_gym.model.contact_rollers import roller_layout
from odd_gym.model.solver import SolverSettings, solver_settings
from odd_gym.params import RobotParams

CONTACT_MODELS = ("virtual", "rollers")
DEFAULT_TIMESTEP = {"virtual": 0.0025, "rollers": 0.0005}

#: Geom groups: 0 = robot/visual, 2 = floor, 3 = hidden collision-only geoms.
GROUP_VISUAL = 0
GROUP_FLOOR = 2
GROUP_HIDDEN = 3

#: Collision bits. The floor has contype FLOOR_BIT; robot collision geoms have conaffinity FLOOR_BIT and
#: contype 0, so they collide with the floor and never with each other. Wheel contacts of the virtual model
#: are explicit pairs (contype = conaffinity = 0).
FLOOR_BIT = 1

IMU_HEIGHT = 0.10
PLATE_THICKNESS = 0.012

_Y_TO_Z = quat_z_to([0.0, 1.0, 0.0])  # rotates a cylinder's local z onto B_y


def _check_contact(contact: str) -> str:
    if contact not in CONTACT_MODELS:
        raise ValueError(f"unknown contact model {contact!r}; expected one of {CONTACT_MODELS}")
    return contact


def _visual(body: mujoco.MjsBody, **kw) -> mujoco.MjsGeom:
    g = body.add_geom(contype=0, conaffinity=0, group=GROUP_VISUAL, mass=0.0, **kw)
    return g


#: Names of the geoms that carry the wheel-floor contacts start with these (ModelIndex reads them the same way).
WHEEL_CONTACT_PREFIXES = ("wheel", "roller")
#: Prefix of the contact sensors that count a body collider's contacts with the floor (one per collider).
TOUCH_SENSOR_PREFIX = "touch_"


def _collider(body: mujoco.MjsBody, name: str, **kw) -> mujoco.MjsGeom:
    """A robot geom that collides with the floor only (used for 'body touches ground': :func:`_add_touch_sensors`
    gives each one a contact sensor)."""
    return body.add_geom(name=name, contype=0, conaffinity=FLOOR_BIT, condim=3, group=GROUP_VISUAL, mass=0.0,
                         friction=[0.6, 0.005, 0.0001], **kw)


def _add_touch_sensors(spec: mujoco.MjSpec) -> None:
    """A contact sensor ("found": the number of contacts, 0 or more) between each body collider and the floor.
    Sensors only read the state, so the dynamics are unchanged; they let the batched plant see a fall without
    reading ``data.contact``."""
    found = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
    for g in list(spec.geoms):
        if (g.contype == 0 and g.conaffinity == FLOOR_BIT and g.group == GROUP_VISUAL and g.name
                and not g.name.startswith(WHEEL_CONTACT_PREFIXES)):
            s = spec.add_sensor(name=TOUCH_SENSOR_PREFIX + g.name, type=mujoco.mjtSensor.mjSENS_CONTACT,
                                objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=g.name,
                                reftype=mujoco.mjtObj.mjOBJ_GEOM, refname="floor")
            s.intprm[0], s.intprm[1], s.intprm[2] = found, 0, 1  # data = found, no reduction, one slot


def _set_inertial(body: mujoco.MjsBody, mass: float, ipos, inertia) -> None:
    body.explicitinertial = True
    body.mass = float(mass)
    body.ipos = [float(v) for v in ipos]
    body.inertia = [float(v) for v in inertia]


def _box_inertia(mass: float, size) -> list[float]:
    a, b, c = (float(s) for s in size)  # full edge lengths
    return [mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12]


def _add_assets(spec: mujoco.MjSpec) -> None:
    spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.32, 0.35, 0.38], rgb2=[0.24, 0.26, 0.29], width=512, height=512,
                     mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=[0.45, 0.48, 0.52])
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.68, 0.82], rgb2=[0.10, 0.12, 0.16], width=256, height=1536)
    floor = spec.add_material(name="floor", texrepeat=[8, 8], texuniform=True, reflectance=0.05)
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    colors = {
        "tyre": ([0.12, 0.12, 0.13, 1], 0.3),
        "roller": ([0.18, 0.18, 0.20, 1], 0.4),
        "hub": ([0.72, 0.74, 0.78, 1], 0.8),
        "mark": ([0.95, 0.55, 0.10, 1], 0.3),
        "mark2": ([0.95, 0.95, 0.95, 1], 0.3),
        "left": ([0.16, 0.38, 0.72, 1], 0.5),
        "right": ([0.72, 0.20, 0.18, 1], 0.5),
        "metal": ([0.55, 0.57, 0.60, 1], 0.9),
        "plate": ([0.22, 0.23, 0.25, 1], 0.5),
        "payload": ([0.78, 0.80, 0.84, 1], 0.5),
        "battery": ([0.15, 0.16, 0.18, 1], 0.4),
        "sensor": ([0.10, 0.10, 0.10, 1], 0.6),
        "accent": ([0.20, 0.75, 0.45, 1], 0.4),
    }
    for name, (rgba, spec_) in colors.items():
        spec.add_material(name=name, rgba=rgba, specular=spec_, shininess=0.4)


def _add_world(spec: mujoco.MjSpec, params: RobotParams) -> None:
    wb = spec.worldbody
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], material="floor",
                contype=FLOOR_BIT, conaffinity=0, condim=3, group=GROUP_FLOOR,
                friction=[params.ground_friction, 0.005, 0.0001])
    wb.add_light(name="sun", pos=[1.0, -1.5, 4.0], dir=[-0.25, 0.375, -1.0], castshadow=True,
                 diffuse=[0.7, 0.7, 0.7], specular=[0.2, 0.2, 0.2],
                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    wb.add_light(name="fill", pos=[-2.0, 2.0, 3.0], dir=[0.5, -0.5, -0.7], castshadow=False,
                 diffuse=[0.3, 0.3, 0.32], specular=[0.0, 0.0, 0.0],
                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.35, 0.35, 0.35]
    spec.visual.headlight.specular = [0.05, 0.05, 0.05]
    spec.visual.quality.shadowsize = 4096
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.stat.extent = 1.0
    spec.stat.center = [0.0, 0.0, 0.3]


def _wheel_visual(spec: mujoco.MjSpec, hub: mujoco.MjsBody, params: RobotParams, alpha: float, i: int,
                  with_rollers_mesh: bool) -> None:
    """Hub disc, roller ring (a mesh: one geom) and two bright spin marks."""
    r, wd = params.wheel_radii[i - 1], params.wheel_width
    _visual(hub, name=f"hub{i}_disc", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.62 * r, 0.5 * wd, 0],
            quat=_Y_TO_Z, material="hub")
    for side in (-1.0, 1.0):
        _visual(hub, name=f"hub{i}_mark{'io'[side > 0]}", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[0.55 * r, 0.002, 0.010], pos=[0.0, side * (0.5 * wd + 0.0015), 0.0],
                material="mark" if side > 0 else "mark2")
    if with_rollers_mesh:
        mesh = _roller_ring_mesh(spec, params, alpha, r, i)
        _visual(hub, name=f"hub{i}_rollers", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh, material="roller")


def _roller_ring_mesh(spec: mujoco.MjSpec, params: RobotParams, alpha: float, radius: float, i: int) -> str:
    """A mesh of the 12 barrel rollers of wheel ``i`` with roller angle ``alpha`` and radius ``radius`` (visual
    only). One mesh per wheel, so that robots with other roller angles or radii have models of the same sizes
    (a batch of randomised robots needs that)."""
    name = f"roller_ring{i}"
    verts, faces = _roller_ring_geometry(float(alpha), float(radius))
    mesh = spec.add_mesh(name=name)
    mesh.uservert = list(verts)
    mesh.userface = list(faces)
    mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    return name


@functools.lru_cache(maxsize=256)
def _roller_ring_geometry(alpha: float, radius: float) -> tuple[tuple[float, ...], tuple[int, ...]]:
    """Flat vertex and face lists of :func:`_roller_ring_mesh` (pure geometry of (alpha, radius): cached, since the
    identification and the randomised robots rebuild models with the same wheels many times)."""
    lay = roller_layout(RobotParams(), alpha, n_rollers=12, radius=radius)  # radius given: params unused
    nu, nv = 7, 10  # stacks along the roller axis, slices around it
    verts, faces = [], []
    a_len, b_rad = lay.semi_axes
    for centre, axis in zip(lay.centres, lay.axes, strict=True):
        e1 = np.cross(axis, [0.0, 1.0, 0.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(axis, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        base = len(verts)
        # barrel truncated at 80 % of the ellipsoid length: flat ends like a real roller
        for iu in range(nu + 1):
            t = -0.8 + 1.6 * iu / nu
            rad = b_rad * math.sqrt(max(1.0 - t * t, 0.0))
            for iv in range(nv):
                ph = 2 * math.pi * iv / nv
                verts.append(centre + axis * (t * a_len) + rad * (math.cos(ph) * e1 + math.sin(ph) * e2))
        for iu in range(nu):
            for iv in range(nv):
                a0 = base + iu * nv + iv
                a1 = base + iu * nv + (iv + 1) % nv
                b0, b1 = a0 + nv, a1 + nv
                faces += [(a0, a1, b1), (a0, b1, b0)]
        for end, iu in ((0, 0), (1, nu)):  # end caps
            c_idx = len(verts)
            verts.append(centre + axis * ((-0.8 if end == 0 else 0.8) * a_len))
            for iv in range(nv):
                a0 = base + iu * nv + iv
                a1 = base + iu * nv + (iv + 1) % nv
                faces.append((c_idx, a1, a0) if end == 0 else (c_idx, a0, a1))
    return (tuple(np.asarray(verts, dtype=float).ravel().tolist()),
            tuple(np.asarray(faces, dtype=int).ravel().tolist()))


def _add_group(spec: mujoco.MjSpec, platform: mujoco.MjsBody, params: RobotParams, side: int,
               dt: float) -> mujoco.MjsBody:
    """Group body (side +1 = left, -1 = right), its slide, frame, motors, slide rail, rack."""
    name = "left_group" if side > 0 else "right_group"
    r, w, wd = params.wheel_radius, params.wheel_spacing, params.wheel_width
    body = platform.add_body(name=name, pos=[0.0, side * params.d_init / 2, 0.0])
    q_lo, q_hi = (params.d_min - params.d_init) / 2, (params.d_max - params.d_init) / 2
    coulomb, stiction, viscous = params.slide_sides[0 if side > 0 else 1]
    # frictionloss is the breakaway force: the constraint holds the slide up to it; the Stribeck actuator
    # (_add_slide_friction) takes the excess off again once the slide moves
    slide = body.add_joint(name="slide_left" if side > 0 else "slide_right", type=mujoco.mjtJoint.mjJNT_SLIDE,
                           axis=[0.0, float(side), 0.0], range=[q_lo, q_hi], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                           frictionloss=coulomb + stiction, damping=viscous, armature=0.0,
                           solref_limit=[0.005, 1.0], solimp_limit=[0.95, 0.99, 0.001, 0.5, 2.0])
    if stiction > 0:
        # MuJoCo's friction constraint creeps in proportion to the force (its regularisation, ~0.7 N s/mm at the
        # default solref); stiffest allowed (2 dt) so that creep stays far below the Stribeck slope stiction / v_s
        slide.solref_friction = [2.0 * dt, 1.0]
    frame_size = [0.11, w + wd + 0.01, 0.03]  # full lengths
    frame_z = r + 0.012 + frame_size[2] / 2
    _set_inertial(body, params.group_mass, [0.0, 0.0, params.group_com_height],
                  _box_inertia(params.group_mass, [0.14, w + wd, 0.16]))
    mat = "left" if side > 0 else "right"
    # collision: the frame above the wheels (fall detection)
    _collider(body, name=f"{name}_frame", type=mujoco.mjtGeom.mjGEOM_BOX,
              size=[s / 2 for s in frame_size], pos=[0.0, 0.0, frame_z], material=mat)
    # a post from the frame down to the axle, between the wheels, and the motors on the axle
    _visual(body, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.5 * (w - wd) - 0.004, frame_z / 2 + 0.005],
            pos=[0.0, 0.0, frame_z / 2 - 0.005], material=mat)
    _visual(body, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.025, 0.5 * (w - wd) - 0.002, 0],
            quat=_Y_TO_Z, material="metal")
    # slide rail (left group: front rail, right group: rear rail) reaching across B to the other group
    x_rail = 0.04 * side
    rail_len = params.d_min
    _visual(body, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, rail_len / 2, 0],
            pos=[x_rail, -side * rail_len / 2, frame_z], quat=_Y_TO_Z, material="metal")
    # sleeve on this group for the other group's rail
    _visual(body, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.014, 0.03, 0.014],
            pos=[-x_rail, -side * (0.5 * (w + wd) - 0.02), frame_z], material="metal")
    # rack (toothed bar) from the group to the pinion under the platform
    _visual(body, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.006, rail_len / 2, 0.006],
            pos=[0.012 * side, -side * rail_len / 2, frame_z + 0.03], material="accent")
    # mounting post + pad on top of the group
    _visual(body, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.5 * (w + wd) - 0.005, 0.004],
            pos=[0.0, 0.0, frame_z + 0.5 * frame_size[2] + 0.004], material="plate")
    return body


def build_spec(params: RobotParams, contact: str = "virtual", timestep: float | None = None,
               solver: str | SolverSettings | None = None) -> mujoco.MjSpec:
    """The :class:`mujoco.MjSpec` of the robot (see :func:`build_model`)."""
    _check_contact(contact)
    dt = DEFAULT_TIMESTEP[contact] if timestep is None else float(timestep)
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"timestep must be a positive number, got {timestep!r}")
    module = contact_virtual if contact == "virtual" else contact_rollers

    spec = mujoco.MjSpec()
    spec.modelname = f"odd_{contact}"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.option.timestep = dt
    spec.option.gravity = [0.0, 0.0, -9.81]
    _add_assets(spec)
    _add_world(spec, params)

    r = params.wheel_radius
    platform = spec.worldbody.add_body(name="platform", pos=[0.0, 0.0, r])
    platform.add_freejoint(name="root")
    box = payload_box_size(params)
    plate_z = max(params.payload_com_height - box[2] / 2 - PLATE_THICKNESS / 2, r + 0.07)
    plate_size = [0.18, 0.20, PLATE_THICKNESS]
    _set_inertial(platform, params.platform_mass, [0.0, 0.0, plate_z], _box_inertia(params.platform_mass, plate_size))
    _collider(platform, name="platform_plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in plate_size],
              pos=[0.0, 0.0, plate_z], material="plate")
    # pinion under the plate (the rack-and-pinion that keeps the platform centred)
    _visual(platform, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.02, 0.012, 0],
            pos=[0.0, 0.0, r + 0.012 + 0.03 + 0.03], material="metal")
    _visual(platform, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.008, (plate_z - r - 0.06) / 2, 0],
            pos=[0.0, 0.0, (plate_z + r + 0.06) / 2], material="metal")
    platform.add_site(name="B", pos=[0.0, 0.0, 0.0], size=[0.012, 0, 0], rgba=[1, 1, 0, 1], group=4)
    platform.add_site(name="imu", pos=[0.0, 0.0, IMU_HEIGHT], size=[0.01, 0, 0], rgba=[0, 1, 0, 1], group=4)
    # the IMU board (visual)
    _visual(platform, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.015, 0.003], pos=[0.0, 0.0, IMU_HEIGHT],
            material="accent")
    cam_pos = np.array([0.95, -0.62, 0.42])
    platform.add_camera(name="track", pos=cam_pos.tolist(),
                        quat=look_at_quat(cam_pos, [0.0, 0.0, 0.17]).tolist(),
                        mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK, fovy=40.0)

    payload = platform.add_body(name="payload", pos=[0.0, 0.0, params.payload_com_height])
    _set_inertial(payload, params.payload_mass, [0, 0, 0], params.payload_inertia)
    _collider(payload, name="payload_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=(box / 2).tolist(),
              material="payload")
    # battery pack band at the bottom and a computer front panel with a status light (visual)
    _visual(payload, type=mujoco.mjtGeom.mjGEOM_BOX, size=[box[0] / 2 + 0.002, box[1] / 2 + 0.002, box[2] * 0.15],
            pos=[0.0, 0.0, -box[2] * 0.33], material="battery")
    _visual(payload, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.002, box[1] * 0.35, box[2] * 0.12],
            pos=[box[0] / 2 + 0.002, 0.0, box[2] * 0.22], material="sensor")
    _visual(payload, type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.003, 0.008, 0.008],
            pos=[box[0] / 2 + 0.004, box[1] * 0.25, box[2] * 0.22], material="accent")
    # a LiDAR puck on top of the payload (visual)
    _visual(payload, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.035, 0.025, 0],
            pos=[0.0, 0.0, box[2] / 2 + 0.025], material="sensor")

    groups = {+1: _add_group(spec, platform, params, +1, dt), -1: _add_group(spec, platform, params, -1, dt)}

    y = wheel_lateral_offsets(params.d_init, params.wheel_spacing)
    springref = suspension_springref(params)
    travel = params.suspension_travel
    carrier_mass = CARRIER_MASS_FRACTION * params.wheel_mass
    for k in range(N_WHEELS):
        i = k + 1
        side = 1 if k < 2 else -1
        alpha = params.roller_angles[k]
        group = groups[side]
        carrier = group.add_body(name=f"carrier{i}", pos=[0.0, float(y[k] - side * params.d_init / 2), 0.0])
        carrier.add_joint(name=f"susp{i}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0],
                          stiffness=params.suspension_stiffness, damping=params.suspension_damping,
                          springref=springref, range=[springref - travel, springref + travel],
                          limited=mujoco.mjtLimited.mjLIMITED_TRUE, solref_limit=[0.005, 1.0])
        _set_inertial(carrier, carrier_mass, [0, 0, 0], [2e-5, 2e-5, 2e-5])
        hub = carrier.add_body(name=f"hub{i}")
        hub.add_joint(name=WHEEL_NAMES[k], type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 1.0, 0.0],
                      armature=params.wheel_armature)
        rest_mass, rest_axle_inertia = module.add_wheel_contact(spec, carrier, hub, params, k)
        hub_mass = params.wheel_mass - carrier_mass - rest_mass
        i_axle = params.wheel_inertia - rest_axle_inertia
        if hub_mass <= 0 or i_axle <= 0:
            raise ValueError("wheel_mass / wheel_inertia too small for the contact model's elements")
        i_perp = 0.5 * i_axle + hub_mass * params.wheel_width**2 / 12
        _set_inertial(hub, hub_mass, [0, 0, 0], [i_perp, i_axle, i_perp])
        _wheel_visual(spec, hub, params, alpha, i, with_rollers_mesh=module.WANTS_ROLLER_MESH)

        spec.add_actuator(name=MOTOR_NAMES[k], target=WHEEL_NAMES[k], trntype=mujoco.mjtTrn.mjTRN_JOINT,
                          gear=[1, 0, 0, 0, 0, 0], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                          ctrlrange=[-2.0 * params.max_wheel_torque, 2.0 * params.max_wheel_torque])

    _add_centering(spec, params, dt)
    _add_slide_friction(spec, params)

    spec.add_sensor(name="imu_gyro", type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="imu")
    spec.add_sensor(name="imu_accel", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="imu")
    spec.add_sensor(name="imu_quat", type=mujoco.mjtSensor.mjSENS_FRAMEQUAT, objtype=mujoco.mjtObj.mjOBJ_SITE,
                    objname="imu")

    _add_touch_sensors(spec)

    # group centres on the wheel axis
    groups[+1].add_site(name="L", pos=[0.0, 0.0, 0.0], size=[0.01, 0, 0], rgba=[0, 0, 1, 1], group=4)
    groups[-1].add_site(name="R", pos=[0.0, 0.0, 0.0], size=[0.01, 0, 0], rgba=[1, 0, 0, 1], group=4)

    module.configure_options(spec, params, dt, solver_settings(solver, contact))
    if params.noslip_iterations > 0:  # a robot's own noslip pass (the realistic profile's) on top of the version's
        spec.option.noslip_iterations = max(spec.option.noslip_iterations, int(params.noslip_iterations))
    if params.centering_backlash > 0 or params.slide_stiction > 0:
        # the play's limit constraint switching on and off (and the Stribeck actuators) want a longer line search:
        # capped at 8, a randomised robot with 0.4 mm play went into a balance limit cycle at 2.5 ms (xdot RMSE
        # 0.81 m/s in the square; 0.15 with 20, as at 1 ms; measured 2026-12-15). The ideal robot keeps its cap.
        spec.option.ls_iterations = max(spec.option.ls_iterations, LS_ITERATIONS_IMPERFECT)
    return spec


#: Line-search iterations of the constraint solver for robots with centering play or slide stiction.
LS_ITERATIONS_IMPERFECT = 20


#: Names of the two Stribeck actuators (left, right slide) and of the centering spring's tendon.
STRIBECK_ACTUATORS = ("stribeck_left", "stribeck_right")
CENTERING_TENDON = "centering_spring"
def _add_centering(spec: mujoco.MjSpec, params: RobotParams, dt: float) -> None:
    """The self-centering rack and pinion between the groups, on ``s = q_left - q_right`` (0: B at the midpoint of L
    and R; the platform sits ``s / 2`` off it).

    * rigid, no play (``centering_stiffness == 0``, ``centering_backlash == 0``; the ideal robot): the joint
      equality ``centering`` holds ``s = 0`` (solref 2 dt: as stiff as the solver allows, ~1.5e4 N/m on ``s`` for
      the default robot at 2.5 ms);
    * rigid beyond a play (``centering_backlash > 0``, stiffness 0): the equality is built inactive and the fixed
      tendon ``centering_spring`` (length ``s``) is limited to ``+-centering_backlash / 2``: free inside, a limit
      constraint as stiff as the equality at the ends (solved implicitly: stable at any step);
    * compliant (``centering_stiffness > 0``): that tendon carries a spring of that stiffness with the dead band
      ``+-centering_backlash / 2`` (MuJoCo's two-value springlength). The spring is explicit under the Euler
      integrator; :func:`build_model` refuses one too stiff to be integrated accurately
      (:data:`CENTERING_OMEGA_DT_MAX`). It has no damper of its own (an explicit tendon damper of 0.1-0.6 of
      critical blew the 2.5 ms step up when the slides broke away, measured): the slides' friction damps it.

    Both elements always exist, so every robot's model has the same sizes (a batch can mix them); the unused one
    exerts no force."""
    eq = spec.add_equality(name="centering", type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                           name1="slide_left", name2="slide_right", data=[0, 1, 0, 0, 0] + [0] * 7,
                           solref=[2 * dt, 1.0], solimp=[0.95, 0.99, 0.001, 0.5, 2])
    k = float(params.centering_stiffness)
    half = 0.5 * float(params.centering_backlash)
    eq.active = k == 0.0 and half == 0.0
    ten = spec.add_tendon(name=CENTERING_TENDON)
    ten.wrap_joint("slide_left", 1.0)
    ten.wrap_joint("slide_right", -1.0)
    ten.springlength = [-half, half]
    ten.stiffness = [k, 0.0, 0.0]  # linear; MuJoCo's two higher-order terms unused
    if k == 0.0 and half > 0.0:
        ten.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        ten.range = [-half, half]
        ten.solref_limit = [2 * dt, 1.0]
        ten.solimp_limit = [0.95, 0.99, 0.001, 0.5, 2.0]


def _add_slide_friction(spec: mujoco.MjSpec, params: RobotParams) -> None:
    """Stribeck friction of the slides: one actuator per slide that pushes *with* the slide's motion,
    ``min(stiction / v_s * |v|, stiction)``, so that with the joint's frictionloss at the breakaway force the net
    friction falls linearly from breakaway (at rest) to Coulomb (``|v| >= slide_stribeck_velocity``).

    The actuator's gain is affine in the joint velocity (``gainprm[2]``) and its control is pinned at 1 by its
    control range, so it is no input (writing ``ctrl`` for it changes nothing); ``forcerange`` clamps it at the
    stiction. With ``slide_stiction == 0`` its gain is 0: no force. Always built (same model sizes)."""
    for name, joint, (_, stiction, _) in zip(STRIBECK_ACTUATORS, ("slide_left", "slide_right"), params.slide_sides,
                                              strict=True):
        a = spec.add_actuator(name=name, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.gaintype = mujoco.mjtGain.mjGAIN_AFFINE
        a.gainprm = [0.0, 0.0, float(stiction) / float(params.slide_stribeck_velocity)] + [0.0] * 7
        a.biastype = mujoco.mjtBias.mjBIAS_NONE
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.ctrlrange = [1.0, 1.0 + 1e-9]
        if stiction > 0:
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = [-float(stiction), float(stiction)]


def build_model(params: RobotParams, contact: str = "virtual", timestep: float | None = None,
                solver: str | SolverSettings | None = None) -> mujoco.MjModel:
    """Compile the ODD robot for ``params``.

    ``contact``: ``"virtual"`` (default; cheap exact Mecanum kinematics, for training) or ``"rollers"``
    (explicit passive rollers, for validation). ``timestep`` defaults to 2.5 ms (virtual) / 0.5 ms (rollers).
    ``solver``: the contact-solver settings, a physics version (``"v1"``, the default, or ``"v0"``, ODD-v0's) or a
    :class:`~odd_gym.model.solver.SolverSettings` (:mod:`odd_gym.model.solver`).
    Unknown ``contact`` or ``solver`` raises :class:`ValueError`.
    """
    model = build_spec(params, contact, timestep, solver).compile()
    if params.centering_stiffness > 0:
        k_max = centering_stiffness_limit(model)
        if params.centering_stiffness > k_max:
            raise ValueError(f"centering_stiffness {params.centering_stiffness:.4g} N/m is too stiff for a "
                             f"{model.opt.timestep * 1e3:g} ms step (at most {k_max:.4g} N/m: the explicit spring "
                             f"oscillates at {CENTERING_OMEGA_DT_MAX} / dt there); lower it or the timestep, or give "
                             f"centering_stiffness 0 (rigid beyond the backlash)")
    return model


#: Largest omega * dt of the centering spring (omega = sqrt(k / m_eff) of the platform-vs-groups mode) that
#: :func:`build_model` accepts. The spring is explicit in MuJoCo's semi-implicit Euler step: unstable beyond
#: omega dt = 2 (2.6e5 N/m blew up at 2.5 ms, omega dt 2.1) and far from converged at 1.4 (a randomised robot
#: with 1.1e5 N/m tracked xdot with 0.74 m/s RMSE at 2.5 ms, 0.15 at 1 and 0.5 ms; measured 2026-12-15).
CENTERING_OMEGA_DT_MAX = 0.5


def centering_stiffness_limit(model: mujoco.MjModel) -> float:
    """N/m: the stiffest centering spring ``model``'s timestep integrates accurately (:data:`CENTERING_OMEGA_DT_MAX`),
    from the effective mass of ``q_left - q_right`` at the reference pose (0.36 kg for the default robot: 1.4e4
    N/m at 2.5 ms, 3.6e5 N/m at 0.5 ms)."""
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    jac = np.zeros((1, model.nv))
    for name, sign in (("slide_left", 1.0), ("slide_right", -1.0)):
        jac[0, model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = sign
    x = np.zeros((1, model.nv))
    mujoco.mj_solveM(model, d, x, jac)
    m_eff = 1.0 / float(jac[0] @ x[0])
    return m_eff * (CENTERING_OMEGA_DT_MAX / float(model.opt.timestep)) ** 2
