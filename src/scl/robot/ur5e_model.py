"""A UR5e arm with a suction tool, generated as URDF text from the manufacturer's DH table.

pybullet_data ships no UR arm, so the model is written here from published facts:

* Standard (distal) Denavit–Hartenberg parameters of the UR5e (Universal Robots, "DH parameters
  for calculations of kinematics and dynamics"): ``d1 = 0.1625``, ``a2 = −0.425``,
  ``a3 = −0.3922``, ``d4 = 0.1333``, ``d5 = 0.0997``, ``d6 = 0.0996`` m and
  ``alpha = [π/2, 0, 0, π/2, −π/2, 0]``. One link transform is
  ``T_{i−1,i} = Rz(θ_i) · Tz(d_i) · Tx(a_i) · Rx(α_i)``.
* Joint ranges ±360° (the elbow is limited to ±180° here, as UR's own description files do,
  because beyond that the forearm runs into the upper arm), joint speed 180°/s for every joint,
  joint torques 150 N·m (base, shoulder, elbow) and 28 N·m (wrists), total mass ≈ 20.6 kg.

Frames. ``base_link`` is DH frame 0: z along the base joint, the arm stretches along −x at
``q = 0`` (this is the UR controller's "Base" frame). URDF link ``i`` (``shoulder_link`` …
``wrist_3_link``) is DH frame ``i−1`` rotated by ``θ_i`` about its z axis, so every revolute
joint turns about its own z axis and each joint's fixed origin is one DH row
``Tz(d) · Tx(a) · Rx(α)``. ``flange`` is DH frame 6 (UR's ``tool0``). The suction tool is a tube
and a short cup on the flange's z axis (or, for an angled tool, bent by ``bend_rad`` about the
flange y axis); ``tool_tip`` sits at the centre of the cup's contact face, z pointing out of the
cup.

Collision geometry is a handful of cylinders and capsules roughly the size of the real links;
the same shapes are used for visuals. Self-collision is not modelled (PyBullet's default).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

ARM_JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
"""The six revolute joints, base to wrist (UR's naming)."""

FLANGE_LINK = "flange"
SUCTION_BODY_LINK = "suction_body"
SUCTION_CUP_LINK = "suction_cup"
TOOL_TIP_LINK = "tool_tip"


@dataclass(frozen=True)
class DHRow:
    """One row of a standard DH table (metres, radians)."""

    d_m: float
    a_m: float
    alpha_rad: float


UR5E_DH: tuple[DHRow, ...] = (
    DHRow(0.1625, 0.0, math.pi / 2),
    DHRow(0.0, -0.425, 0.0),
    DHRow(0.0, -0.3922, 0.0),
    DHRow(0.1333, 0.0, math.pi / 2),
    DHRow(0.0997, 0.0, -math.pi / 2),
    DHRow(0.0996, 0.0, 0.0),
)


@dataclass(frozen=True)
class SuctionToolSpec:
    """A suction tool on the flange: a tube, then a short cup whose face is the tool tip.

    With ``bend_rad > 0`` the tool is an angled one (as sold for reaching side faces): the tube
    runs ``body_length_m`` along the flange z axis, turns by ``bend_rad`` about the flange's y
    axis, then a thin neck of ``neck_length_m`` (radius ``neck_radius_m``) carries the cup. A 45°
    bend lets the same wrist tilt (45°) point the cup straight down or straight sideways, so a
    block can be gripped on a side face a centimetre above the table without the wrist touching
    it. ``bend_rad = 0`` and ``neck_length_m = 0`` is the straight tool.
    """

    body_radius_m: float = 0.0125
    body_length_m: float = 0.055
    cup_radius_m: float = 0.010
    cup_length_m: float = 0.020
    body_mass_kg: float = 0.15
    cup_mass_kg: float = 0.02
    bend_rad: float = 0.0
    neck_length_m: float = 0.0
    neck_radius_m: float = 0.005
    holding_force_n: float = 18.8
    """The cup's rated holding force at the ejector's −60 kPa (18.8 N over a 20 mm cup): a
    datasheet figure; the simulated vacuum holds up to this (``scl.sim.episode.cell_for``)."""

    @property
    def length_m(self) -> float:
        """Flange-to-tip distance measured along the tool (equal to the straight distance along
        the flange z axis for a straight tool)."""
        return self.body_length_m + self.neck_length_m + self.cup_length_m

    @property
    def T_flange_tool(self) -> FloatArray:
        """Tool-tip frame in the flange frame: ``Tz(body) · Ry(bend) · Tz(neck + cup)``."""
        c, s = math.cos(self.bend_rad), math.sin(self.bend_rad)
        bend = np.array([[c, 0.0, s, 0.0], [0.0, 1.0, 0.0, 0.0], [-s, 0.0, c, 0.0], [0, 0, 0, 1.0]])
        T_body = np.eye(4)
        T_body[2, 3] = self.body_length_m
        T_cup = np.eye(4)
        T_cup[2, 3] = self.neck_length_m + self.cup_length_m
        return T_body @ bend @ T_cup


ANGLED_SUCTION_TOOL = SuctionToolSpec(
    body_radius_m=0.008,
    body_length_m=0.05,
    cup_radius_m=0.006,
    cup_length_m=0.012,
    body_mass_kg=0.12,
    cup_mass_kg=0.01,
    bend_rad=math.pi / 4,
    neck_length_m=0.058,
    neck_radius_m=0.005,
    holding_force_n=6.8,
)
"""The executor's tool: a 12 mm bellows cup (it seals on the catalog's 15 mm faces; −60 kPa over
it holds ≈ 6.8 N, the heaviest block weighs 0.32 N) on a 45° angled 16 mm tube (see
:class:`SuctionToolSpec`); with the cup horizontal 8.5 mm above the table (the centre of a
roof's end face) the tube's elbow clears the table by ≈ 3 mm."""


@dataclass(frozen=True)
class UR5eSpec:
    """Everything the URDF and the kinematics are generated from."""

    dh: tuple[DHRow, ...] = UR5E_DH
    lower_rad: tuple[float, ...] = (
        -2 * math.pi,
        -2 * math.pi,
        -math.pi,
        -2 * math.pi,
        -2 * math.pi,
        -2 * math.pi,
    )
    upper_rad: tuple[float, ...] = (
        2 * math.pi,
        2 * math.pi,
        math.pi,
        2 * math.pi,
        2 * math.pi,
        2 * math.pi,
    )
    max_velocity_rad_s: tuple[float, ...] = (math.pi,) * 6
    max_effort_nm: tuple[float, ...] = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
    base_mass_kg: float = 2.9
    link_masses_kg: tuple[float, ...] = (3.761, 8.058, 2.846, 1.37, 1.3, 0.365)
    friction: float = 0.5
    tool: SuctionToolSpec = field(default_factory=SuctionToolSpec)

    @property
    def lower_array(self) -> FloatArray:
        return np.asarray(self.lower_rad, dtype=np.float64)

    @property
    def upper_array(self) -> FloatArray:
        return np.asarray(self.upper_rad, dtype=np.float64)

    @property
    def total_mass_kg(self) -> float:
        """Arm mass without the tool (the datasheet's 20.6 kg)."""
        return self.base_mass_kg + sum(self.link_masses_kg)


UR5E_SPEC = UR5eSpec()


# --------------------------------------------------------------------------------------------
# Forward kinematics (pure numpy)
# --------------------------------------------------------------------------------------------


def dh_transform(theta_rad: float, row: DHRow) -> FloatArray:
    """``Rz(θ) · Tz(d) · Tx(a) · Rx(α)`` as a 4×4 matrix."""
    ct, st = math.cos(theta_rad), math.sin(theta_rad)
    ca, sa = math.cos(row.alpha_rad), math.sin(row.alpha_rad)
    return np.array(
        [
            [ct, -st * ca, st * sa, row.a_m * ct],
            [st, ct * ca, -ct * sa, row.a_m * st],
            [0.0, sa, ca, row.d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def dh_frames(q_rad: ArrayLike, spec: UR5eSpec = UR5E_SPEC) -> list[FloatArray]:
    """``[T_base_F0, T_base_F1, …, T_base_F6]``: every DH frame in the base frame."""
    q = np.asarray(q_rad, dtype=np.float64).reshape(6)
    frames = [np.eye(4)]
    for theta, row in zip(q, spec.dh, strict=True):
        frames.append(frames[-1] @ dh_transform(float(theta), row))
    return frames


def T_flange_tool(spec: UR5eSpec = UR5E_SPEC) -> FloatArray:
    """The fixed tool-tip transform (a translation along the flange z axis for a straight
    tool; see :attr:`SuctionToolSpec.T_flange_tool`)."""
    return spec.tool.T_flange_tool


def forward_kinematics(q_rad: ArrayLike, spec: UR5eSpec = UR5E_SPEC) -> FloatArray:
    """``T_base_flange`` (4×4) for joint angles ``q_rad`` (6,)."""
    return dh_frames(q_rad, spec)[-1]


def forward_kinematics_tool(q_rad: ArrayLike, spec: UR5eSpec = UR5E_SPEC) -> FloatArray:
    """``T_base_tool`` (4×4): the suction tip frame for joint angles ``q_rad``."""
    return forward_kinematics(q_rad, spec) @ T_flange_tool(spec)


# --------------------------------------------------------------------------------------------
# URDF text
# --------------------------------------------------------------------------------------------

_ALONG_Z = (0.0, 0.0, 0.0)
_ALONG_X = (0.0, math.pi / 2, 0.0)
_ALONG_Y = (math.pi / 2, 0.0, 0.0)


@dataclass(frozen=True)
class _Shape:
    """A cylinder or capsule (its ``length_m`` excludes a capsule's end caps) in a link frame."""

    kind: str
    radius_m: float
    length_m: float
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float] = _ALONG_Z


def _link_shapes(spec: UR5eSpec) -> dict[str, list[_Shape]]:
    """Collision/visual shapes per link, in URDF link frames (see the module docstring).

    Lateral offsets follow the real arm: the upper arm runs 0.138 m out along the shoulder axis,
    the forearm 0.007 m, and the wrist-1 link makes up the rest of ``d4``.
    """
    d1, a2, a3 = spec.dh[0].d_m, spec.dh[1].a_m, spec.dh[2].a_m
    d6 = spec.dh[5].d_m
    tool = spec.tool
    return {
        "base_link": [_Shape("cylinder", 0.075, 0.086, (0.0, 0.0, 0.043))],
        "shoulder_link": [
            _Shape("cylinder", 0.060, 0.1325, (0.0, 0.0, 0.156)),
            _Shape("cylinder", 0.060, 0.140, (0.0, -0.070, d1), _ALONG_Y),
        ],
        "upper_arm_link": [
            _Shape("capsule", 0.045, abs(a2), (a2 / 2, 0.0, 0.138), _ALONG_X),
            _Shape("cylinder", 0.050, 0.140, (a2, 0.0, 0.070)),
        ],
        "forearm_link": [_Shape("capsule", 0.035, abs(a3), (a3 / 2, 0.0, 0.007), _ALONG_X)],
        "wrist_1_link": [_Shape("cylinder", 0.045, 0.120, (0.0, 0.0, 0.030))],
        "wrist_2_link": [_Shape("cylinder", 0.045, 0.100, (0.0, 0.0, 0.005))],
        "wrist_3_link": [
            _Shape("cylinder", 0.045, 0.130, (0.0, 0.0, 0.020)),
            _Shape("cylinder", 0.0315, d6 - 0.085, (0.0, 0.0, (0.085 + d6) / 2)),
        ],
        FLANGE_LINK: [],
        SUCTION_BODY_LINK: [
            _Shape(
                "cylinder", tool.body_radius_m, tool.body_length_m, (0, 0, tool.body_length_m / 2)
            )
        ],
        SUCTION_CUP_LINK: [
            _Shape(
                "cylinder",
                tool.cup_radius_m,
                tool.cup_length_m,
                (0, 0, tool.neck_length_m + tool.cup_length_m / 2),
            )
        ]
        + (
            [
                _Shape(
                    "cylinder",
                    tool.neck_radius_m,
                    tool.neck_length_m,
                    (0, 0, tool.neck_length_m / 2),
                )
            ]
            if tool.neck_length_m > 0
            else []
        ),
        TOOL_TIP_LINK: [],
    }


_COLOURS = {
    "base_link": "0.6 0.6 0.65 1",
    "shoulder_link": "0.35 0.55 0.8 1",
    "upper_arm_link": "0.75 0.75 0.78 1",
    "forearm_link": "0.75 0.75 0.78 1",
    "wrist_1_link": "0.35 0.55 0.8 1",
    "wrist_2_link": "0.35 0.55 0.8 1",
    "wrist_3_link": "0.35 0.55 0.8 1",
    SUCTION_BODY_LINK: "0.2 0.2 0.2 1",
    SUCTION_CUP_LINK: "0.1 0.1 0.1 1",
}


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _cylinder_inertia(mass_kg: float, radius_m: float, length_m: float) -> tuple[float, ...]:
    """Diagonal inertia (ixx, iyy, izz) of a solid cylinder about its centre, axis along z."""
    i_side = mass_kg * (3 * radius_m**2 + length_m**2) / 12.0
    return (i_side, i_side, 0.5 * mass_kg * radius_m**2)


def _geometry_xml(shape: _Shape) -> str:
    return f'<{shape.kind} radius="{shape.radius_m:.9g}" length="{shape.length_m:.9g}"/>'


def _link_xml(name: str, mass_kg: float, shapes: list[_Shape], friction: float) -> str:
    """A link whose inertia is that of its first shape (a point-like link when it has none)."""
    if shapes:
        main = shapes[0]
        length = main.length_m + (2 * main.radius_m if main.kind == "capsule" else 0.0)
        ixx, iyy, izz = _cylinder_inertia(mass_kg, main.radius_m, length)
        inertial_origin = f'<origin xyz="{_fmt(main.xyz)}" rpy="{_fmt(main.rpy)}"/>'
    else:
        ixx = iyy = izz = max(mass_kg * 1e-4, 1e-7)
        inertial_origin = '<origin xyz="0 0 0" rpy="0 0 0"/>'
    parts = [
        f'  <link name="{name}">',
        "    <inertial>",
        f"      {inertial_origin}",
        f'      <mass value="{mass_kg:.9g}"/>',
        f'      <inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>',
        "    </inertial>",
    ]
    colour = _COLOURS.get(name, "0.5 0.5 0.5 1")
    for shape in shapes:
        origin = f'<origin xyz="{_fmt(shape.xyz)}" rpy="{_fmt(shape.rpy)}"/>'
        geometry = _geometry_xml(shape)
        parts += [
            "    <visual>",
            f"      {origin}",
            f"      <geometry>{geometry}</geometry>",
            f'      <material name="{name}_colour"><color rgba="{colour}"/></material>',
            "    </visual>",
            "    <collision>",
            f"      {origin}",
            f"      <geometry>{geometry}</geometry>",
            "    </collision>",
        ]
    parts += [
        "    <contact>",
        f'      <lateral_friction value="{friction:.9g}"/>',
        '      <restitution value="0"/>',
        "    </contact>",
        "  </link>",
    ]
    return "\n".join(parts)


def _joint_xml(
    name: str,
    kind: str,
    parent: str,
    child: str,
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    limits: tuple[float, float, float, float] | None = None,
) -> str:
    parts = [
        f'  <joint name="{name}" type="{kind}">',
        f'    <parent link="{parent}"/>',
        f'    <child link="{child}"/>',
        f'    <origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>',
    ]
    if limits is not None:
        lower, upper, effort, velocity = limits
        parts += [
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{lower:.9g}" upper="{upper:.9g}" effort="{effort:.9g}" '
            f'velocity="{velocity:.9g}"/>',
            '    <dynamics damping="0" friction="0"/>',
        ]
    parts.append("  </joint>")
    return "\n".join(parts)


ARM_LINK_NAMES: tuple[str, ...] = (
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)


def urdf_text(spec: UR5eSpec = UR5E_SPEC) -> str:
    """The robot description (URDF XML) for ``spec``: six revolute joints, then the tool."""
    shapes = _link_shapes(spec)
    tool = spec.tool
    blocks = [
        '<?xml version="1.0"?>',
        "<!-- Generated by scl.robot.ur5e_model from the UR5e DH table; do not edit. -->",
        '<robot name="ur5e_suction">',
        _link_xml("base_link", spec.base_mass_kg, shapes["base_link"], spec.friction),
    ]
    parents = ("base_link", *ARM_LINK_NAMES)
    for i, (joint, link) in enumerate(zip(ARM_JOINT_NAMES, ARM_LINK_NAMES, strict=True)):
        blocks.append(_link_xml(link, spec.link_masses_kg[i], shapes[link], spec.friction))
        if i == 0:
            xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        else:
            row = spec.dh[i - 1]
            xyz, rpy = (row.a_m, 0.0, row.d_m), (row.alpha_rad, 0.0, 0.0)
        limits = (
            spec.lower_rad[i],
            spec.upper_rad[i],
            spec.max_effort_nm[i],
            spec.max_velocity_rad_s[i],
        )
        blocks.append(_joint_xml(joint, "revolute", parents[i], link, xyz, rpy, limits))
    last = spec.dh[5]
    tail = [
        (FLANGE_LINK, 1e-3, "flange_joint", "wrist_3_link", (last.a_m, 0.0, last.d_m)),
        (SUCTION_BODY_LINK, tool.body_mass_kg, "suction_body_joint", FLANGE_LINK, (0, 0, 0)),
        (
            SUCTION_CUP_LINK,
            tool.cup_mass_kg,
            "suction_cup_joint",
            SUCTION_BODY_LINK,
            (0.0, 0.0, tool.body_length_m),
        ),
        (
            TOOL_TIP_LINK,
            1e-3,
            "tool_tip_joint",
            SUCTION_CUP_LINK,
            (0.0, 0.0, tool.neck_length_m + tool.cup_length_m),
        ),
    ]
    for link, mass, joint, parent, xyz in tail:
        blocks.append(_link_xml(link, mass, shapes[link], spec.friction))
        rpy = (0.0, 0.0, 0.0)
        if link == FLANGE_LINK:
            rpy = (last.alpha_rad, 0.0, 0.0)
        elif link == SUCTION_CUP_LINK:
            rpy = (0.0, tool.bend_rad, 0.0)  # the angled tool's bend (0 for a straight one)
        blocks.append(_joint_xml(joint, "fixed", parent, link, xyz, rpy))
    blocks.append("</robot>")
    return "\n".join(blocks) + "\n"


def write_urdf(spec: UR5eSpec = UR5E_SPEC, directory: str | os.PathLike[str] | None = None) -> Path:
    """Write the URDF for ``spec`` and return its path.

    The file name carries a hash of the text, so different specs never collide and concurrent
    writers (parallel workers) produce the same file; the write is atomic (temp file + rename).
    The default directory is ``<system temp>/scl-robot``.
    """
    text = urdf_text(spec)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = Path(directory) if directory is not None else Path(tempfile.gettempdir()) / "scl-robot"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"ur5e_suction_{digest}.urdf"
    if path.exists() and path.read_text() == text:
        return path
    fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=".ur5e_", suffix=".urdf")
    with os.fdopen(fd, "w") as handle:
        handle.write(text)
    os.replace(tmp_name, path)
    return path
