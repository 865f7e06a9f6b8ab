"""Robot arm models: MJCF written from published Denavit-Hartenberg and inertial parameters.

Two arms ship with the package (``jaxskill/sim/ur5.xml``, ``jaxskill/sim/iiwa7.xml``), both generated
by :func:`arm_xml` from the tables below (``python -m jaxskill.sim.arms`` rewrites them):

* **UR5** (Zhang et al.'s admittance-controlled arm): standard DH d1 = 0.089159, a2 = -0.425,
  a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m; link masses 3.7, 8.393, 2.275, 1.219,
  1.219, 0.1879 kg and centres of mass as Universal Robots publish them; torque limits 150 N·m (base,
  shoulder, elbow) and 28 N·m (wrists).
* **iiwa 7** (Srivastava's Cartesian-impedance rig): standard DH d1 = 0.34, d3 = 0.4, d5 = 0.4,
  d7 = 0.126 m, alternating ±90° twists; link masses of the iiwa 7 R800 dynamic model (3.45, 3.48,
  4.06, 3.48, 2.16, 2.35, 3.13 kg); torque limits 176, 176, 110, 110, 110, 40, 40 N·m.

The makers publish masses and centres of mass, not full inertia tensors, so each link's rotational
inertia is that of a solid cylinder along the link (radius ``radius``), a common approximation.
Every arm has torque motors (``ctrl`` = joint torque, clamped to the limits), joint damping and
armature (reflected rotor inertia), a site ``ft`` at the flange (the force/torque sensor) and a site
``ee`` at the tool tip. Joint limits and contacts are off: the differentiated path must stay
constraint-free (MJX reverse-mode gradients are wrong with active constraints).
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass

import numpy as np

_HERE = pathlib.Path(__file__).parent


@dataclass(frozen=True)
class ArmSpec:
    """Published parameters of one arm (SI units). ``com`` is each link's centre of mass in its DH frame."""

    name: str
    d: tuple
    a: tuple
    alpha: tuple
    mass: tuple
    com: tuple
    torque_limit: tuple
    radius: tuple
    damping: tuple
    armature: tuple
    tool_length: float
    home: tuple


UR5 = ArmSpec(
    name="ur5",
    d=(0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823),
    a=(0.0, -0.425, -0.39225, 0.0, 0.0, 0.0),
    alpha=(math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
    mass=(3.7, 8.393, 2.275, 1.219, 1.219, 0.1879),
    com=((0.0, -0.02561, 0.00193), (0.2125, 0.0, 0.11336), (0.15, 0.0, 0.0265),
         (0.0, -0.0018, 0.01634), (0.0, 0.0018, 0.01634), (0.0, 0.0, -0.001159)),
    torque_limit=(150.0, 150.0, 150.0, 28.0, 28.0, 28.0),
    radius=(0.06, 0.054, 0.045, 0.04, 0.04, 0.035),
    damping=(2.0, 2.0, 1.5, 0.5, 0.5, 0.5),
    armature=(0.2, 0.2, 0.1, 0.03, 0.03, 0.03),
    tool_length=0.1,
    # Elbow up, tool pointing down, in front of the base (a usual UR working pose).
    home=(0.0, -1.9, 1.9, -1.571, -1.571, 0.0),
)

IIWA7 = ArmSpec(
    name="iiwa7",
    d=(0.34, 0.0, 0.4, 0.0, 0.4, 0.0, 0.126),
    a=(0.0,) * 7,
    alpha=(-math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, 0.0),
    mass=(3.4525, 3.4821, 4.05623, 3.4822, 2.1633, 2.3466, 3.129),
    com=((0.0, 0.03, -0.12), (0.0, -0.04, 0.06), (0.0, 0.03, -0.13), (0.0, 0.04, 0.07),
         (0.0, -0.03, -0.12), (0.0, 0.0, 0.0), (0.0, 0.0, -0.02)),
    torque_limit=(176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0),
    radius=(0.07, 0.07, 0.06, 0.06, 0.055, 0.05, 0.045),
    damping=(1.0, 1.0, 0.8, 0.8, 0.5, 0.3, 0.3),
    armature=(0.3, 0.3, 0.2, 0.2, 0.1, 0.05, 0.05),
    tool_length=0.05,
    home=(0.0, 0.6, 0.0, -1.4, 0.0, 1.1, 0.0),
)

ARMS = {spec.name: spec for spec in (UR5, IIWA7)}


def dh_transform(d, a, alpha, theta) -> np.ndarray:
    """4x4 standard DH transform Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct],
                     [st, ct * ca, -ct * sa, a * st],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def dh_forward_kinematics(spec: ArmSpec, q) -> np.ndarray:
    """Flange pose (4x4) from the DH table, float64 numpy: the reference the MJCF is tested against."""
    pose = np.eye(4)
    for i, qi in enumerate(np.asarray(q, dtype=float)):
        pose = pose @ dh_transform(spec.d[i], spec.a[i], spec.alpha[i], qi)
    return pose


def _fmt(v) -> str:
    return " ".join(f"{x:.6g}" if abs(x) > 1e-12 else "0" for x in v)


def _cylinder_inertia(mass, radius, length):
    # Solid cylinder about its centre, axis along local z.
    length = max(length, 2 * radius)
    i_axial = 0.5 * mass * radius**2
    i_perp = mass * (3 * radius**2 + length**2) / 12
    return i_perp, i_perp, i_axial


def arm_xml(spec: ArmSpec) -> str:
    """The MJCF of an arm built from its DH table.

    Body ``link{i}`` sits at DH frame i-1 and turns about its local z (joint ``j{i}``); the child body
    is placed at ``Tz(d_i) Tx(a_i) Rx(alpha_i)``, so at ``q = 0`` MuJoCo's kinematics equal the DH chain.
    """
    lines = [f'<mujoco model="{spec.name}">',
             '  <compiler angle="radian" autolimits="true"/>',
             '  <option timestep="0.002" integrator="Euler">',
             '    <flag contact="disable"/>',
             '  </option>',
             '  <default>',
             '    <geom type="capsule" contype="0" conaffinity="0" rgba="0.6 0.65 0.7 1"/>',
             '    <joint type="hinge" axis="0 0 1" limited="false"/>',
             '  </default>',
             '  <worldbody>',
             '    <geom name="base" type="cylinder" size="0.07 0.04" pos="0 0 0.04" rgba="0.3 0.3 0.3 1"/>']
    indent = "    "
    n = len(spec.d)
    for i in range(n):
        d, a, alpha = spec.d[i], spec.a[i], spec.alpha[i]
        pos = "0 0 0" if i == 0 else _fmt((spec.a[i - 1], 0.0, spec.d[i - 1]))
        quat = "1 0 0 0" if i == 0 else _fmt((math.cos(spec.alpha[i - 1] / 2), math.sin(spec.alpha[i - 1] / 2), 0, 0))
        lines.append(f'{indent}<body name="link{i + 1}" pos="{pos}" quat="{quat}">')
        indent += "  "
        lines.append(f'{indent}<joint name="j{i + 1}" damping="{spec.damping[i]:g}" armature="{spec.armature[i]:g}"/>')
        # Centre of mass: given in DH frame i, i.e. after Tz(d) Tx(a) Rx(alpha) from this body.
        rot = dh_transform(d, a, alpha, 0.0)
        com = rot[:3, :3] @ np.asarray(spec.com[i]) + rot[:3, 3]
        length = math.hypot(a, d)
        inertia = _cylinder_inertia(spec.mass[i], spec.radius[i], length)
        # Cylinder axis along the link's longer offset (z for d, x for a).
        if abs(a) > abs(d):
            inertia = (inertia[2], inertia[0], inertia[1])
        lines.append(f'{indent}<inertial pos="{_fmt(com)}" mass="{spec.mass[i]:g}" diaginertia="{_fmt(inertia)}"/>')
        r = spec.radius[i]
        if abs(d) > 1e-9:
            lines.append(f'{indent}<geom fromto="0 0 0 0 0 {d:.6g}" size="{r:g}"/>')
        if abs(a) > 1e-9:
            lines.append(f'{indent}<geom fromto="0 0 {d:.6g} {a:.6g} 0 {d:.6g}" size="{r:g}"/>')
    # Flange frame = DH frame n, a fixed child of the last link.
    rot = dh_transform(spec.d[-1], spec.a[-1], spec.alpha[-1], 0.0)
    qw, qx = math.cos(spec.alpha[-1] / 2), math.sin(spec.alpha[-1] / 2)
    lines.append(f'{indent}<body name="tool" pos="{_fmt(rot[:3, 3])}" quat="{_fmt((qw, qx, 0, 0))}">')
    lines.append(f'{indent}  <site name="ft" pos="0 0 0" size="0.01"/>')
    lines.append(f'{indent}  <geom fromto="0 0 0 0 0 {spec.tool_length:g}" size="0.02" rgba="0.9 0.5 0.1 1"/>')
    lines.append(f'{indent}  <site name="ee" pos="0 0 {spec.tool_length:g}" size="0.012" rgba="1 0 0 1"/>')
    lines.append(f"{indent}</body>")
    for _ in range(n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines.append("  </worldbody>")
    lines.append("  <actuator>")
    for i in range(n):
        lim = spec.torque_limit[i]
        lines.append(f'    <motor name="m{i + 1}" joint="j{i + 1}" ctrlrange="{-lim:g} {lim:g}"/>')
    lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def scene_xml(arm: str, *, world: str = "", sections: str = "", tool: str = "") -> str:
    """A shipped arm's MJCF with scene elements added: ``world`` inside ``<worldbody>``, ``tool`` inside
    the tool body (payloads), ``sections`` at the top level (``<tendon>``, ``<equality>``, ...)."""
    xml = xml_path(arm).read_text()
    tool_tag = '<site name="ft"'
    if tool:
        xml = xml.replace(tool_tag, tool.strip() + "\n" + tool_tag, 1)
    xml = xml.replace("  </worldbody>", world.rstrip() + "\n  </worldbody>", 1)
    return xml.replace("</mujoco>", sections.rstrip() + "\n</mujoco>", 1)


def xml_path(name: str) -> pathlib.Path:
    """Path of a shipped arm MJCF (``'ur5'`` or ``'iiwa7'``)."""
    if name not in ARMS:
        raise ValueError(f"arm must be one of {sorted(ARMS)}, got {name!r}.")
    return _HERE / f"{name}.xml"


def write_shipped() -> None:
    """Regenerate the shipped MJCF files from the tables."""
    for name, spec in ARMS.items():
        xml_path(name).write_text(arm_xml(spec))


if __name__ == "__main__":
    write_shipped()
