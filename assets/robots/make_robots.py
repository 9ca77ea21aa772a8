#!/usr/bin/env python3
"""Writes arm7.urdf and mobile_arm.urdf (run from this folder: `python3 make_robots.py`).

The arm's kinematics (joint origins, axes, limits, velocity and effort limits) are the Franka
Emika Panda's published values; link masses are the identified values of Gaz et al. (2019)
rounded; inertias and collision shapes are primitives (cylinders between consecutive joint
origins, boxes for the hand and fingers) computed here, so that the URDF needs no meshes.
"""
import math

PI2 = math.pi / 2

# name, origin xyz, origin rpy, lower, upper, effort, velocity (Panda datasheet / URDF)
ARM_JOINTS = [
    ("joint1", (0, 0, 0.333), (0, 0, 0), -2.8973, 2.8973, 87, 2.175),
    ("joint2", (0, 0, 0), (-PI2, 0, 0), -1.7628, 1.7628, 87, 2.175),
    ("joint3", (0, -0.316, 0), (PI2, 0, 0), -2.8973, 2.8973, 87, 2.175),
    ("joint4", (0.0825, 0, 0), (PI2, 0, 0), -3.0718, -0.0698, 87, 2.175),
    ("joint5", (-0.0825, 0.384, 0), (-PI2, 0, 0), -2.8973, 2.8973, 12, 2.61),
    ("joint6", (0, 0, 0), (PI2, 0, 0), -0.0175, 3.7525, 12, 2.61),
    ("joint7", (0.088, 0, 0), (PI2, 0, 0), -2.8973, 2.8973, 12, 2.61),
]
# (mass, collision/visual segments in the link frame: (start, end, radius))
ARM_LINKS = [
    ("link0", 3.0, [((0, 0, 0.0), (0, 0, 0.25), 0.07)]),
    ("link1", 4.97, [((0, 0, -0.08), (0, 0, 0.0), 0.065)]),
    ("link2", 0.65, [((0, 0, 0.0), (0, -0.18, 0), 0.06)]),
    ("link3", 3.23, [((0, 0, -0.12), (0, 0, 0.0), 0.06), ((0, 0, 0), (0.0825, 0, 0), 0.055)]),
    ("link4", 3.59, [((0, 0, 0), (-0.0825, 0.1, 0), 0.055)]),
    ("link5", 1.23, [((0, 0, -0.24), (0, 0, -0.05), 0.05), ((0, 0.06, -0.26), (0, 0.06, -0.16), 0.035)]),
    ("link6", 1.67, [((0, 0, 0), (0.088, 0, 0), 0.05)]),
    ("link7", 0.74, [((0, 0, -0.02), (0, 0, 0.09), 0.045)]),
]
COLOURS = {"white": (0.92, 0.92, 0.94, 1), "grey": (0.35, 0.37, 0.4, 1), "dark": (0.15, 0.15, 0.17, 1),
           "blue": (0.2, 0.35, 0.6, 1), "black": (0.05, 0.05, 0.05, 1)}


def f(v):
    return " ".join(f"{x:.6g}" for x in v)


def cylinder_between(a, b, r):
    """origin xyz, rpy and length of a URDF cylinder (along its z) from a to b."""
    d = [b[i] - a[i] for i in range(3)]
    length = math.sqrt(sum(x * x for x in d))
    mid = [(a[i] + b[i]) / 2 for i in range(3)]
    dx, dy, dz = (x / length for x in d)
    pitch = math.acos(max(-1, min(1, dz)))
    yaw = math.atan2(dy, dx)
    return mid, (0, pitch, yaw), length


def inertia_cylinder(m, r, l):
    ixx = m * (3 * r * r + l * l) / 12
    return ixx, ixx, m * r * r / 2


def link_xml(name, mass, segments, colour, extra=""):
    # inertial: one cylinder approximating the whole link (first segment), mass at its middle
    mid, rpy, length = cylinder_between(*segments[0][:2], segments[0][2])
    ixx, iyy, izz = inertia_cylinder(mass, segments[0][2], length)
    out = [f'  <link name="{name}">',
           f'    <inertial><origin xyz="{f(mid)}" rpy="{f(rpy)}"/><mass value="{mass}"/>'
           f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>']
    for a, b, r in segments:
        mid, rpy, length = cylinder_between(a, b, r)
        geo = f'<origin xyz="{f(mid)}" rpy="{f(rpy)}"/><geometry><cylinder radius="{r}" length="{length:.6g}"/></geometry>'
        out.append(f'    <visual>{geo}<material name="{colour}"/></visual>')
        out.append(f'    <collision>{geo}</collision>')
        for end in (a, b):  # rounded ends for the look (visual only)
            out.append(f'    <visual><origin xyz="{f(end)}"/><geometry><sphere radius="{r}"/></geometry><material name="{colour}"/></visual>')
    out.append(extra)
    out.append("  </link>")
    return "\n".join(x for x in out if x)


def box_link(name, mass, size, centre, colour, collide=True):
    sx, sy, sz = size
    ixx, iyy, izz = mass * (sy * sy + sz * sz) / 12, mass * (sx * sx + sz * sz) / 12, mass * (sx * sx + sy * sy) / 12
    geo = f'<origin xyz="{f(centre)}"/><geometry><box size="{f(size)}"/></geometry>'
    return "\n".join([
        f'  <link name="{name}">',
        f'    <inertial><origin xyz="{f(centre)}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>',
        f'    <visual>{geo}<material name="{colour}"/></visual>',
        f'    <collision>{geo}</collision>' if collide else "",
        "  </link>"]).replace("\n\n", "\n")


def fixed(name, parent, child, xyz, rpy=(0, 0, 0)):
    return (f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{f(xyz)}" rpy="{f(rpy)}"/></joint>')


def frame_link(name):
    return f'  <link name="{name}"/>'


def arm(prefix_parent=None, mount_xyz=(0, 0, 0)):
    parts = []
    colours = ["dark", "white", "white", "white", "white", "white", "white", "dark"]
    for (name, mass, segs), colour in zip(ARM_LINKS, colours):
        parts.append(link_xml(name, mass, segs, colour))
    if prefix_parent:
        parts.append(fixed("arm_mount", prefix_parent, "link0", mount_xyz))
    for i, (name, xyz, rpy, lo, hi, effort, vel) in enumerate(ARM_JOINTS):
        parts.append(
            f'  <joint name="{name}" type="revolute"><parent link="link{i}"/><child link="link{i + 1}"/>'
            f'<origin xyz="{f(xyz)}" rpy="{f(rpy)}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="{vel}"/><dynamics damping="0.0"/></joint>')
    # flange (0.107 along link7 z) and the hand, turned -45 degrees as on the Panda
    parts.append(box_link("hand", 0.73, (0.05, 0.18, 0.05), (0, 0, 0.03), "white"))
    parts.append(fixed("hand_joint", "link7", "hand", (0, 0, 0.107), (0, 0, -math.pi / 4)))
    for side, sign in (("left", 1), ("right", -1)):
        parts.append(box_link(f"{side}finger", 0.05, (0.02, 0.012, 0.05), (0, sign * 0.006, 0.03), "dark"))
    parts.append('  <joint name="finger_joint1" type="prismatic"><parent link="hand"/><child link="leftfinger"/>'
                 '<origin xyz="0 0 0.0584"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/></joint>')
    parts.append('  <joint name="finger_joint2" type="prismatic"><parent link="hand"/><child link="rightfinger"/>'
                 '<origin xyz="0 0 0.0584"/><axis xyz="0 -1 0"/><limit lower="0" upper="0.04" effort="70" velocity="0.2"/>'
                 '<mimic joint="finger_joint1"/></joint>')
    # tool centre point between the finger pads, and the wrist camera (optical frame: z forward,
    # x right, y down) on the hand, looking along the fingers
    parts.append(frame_link("tcp"))
    parts.append(fixed("tcp_joint", "hand", "tcp", (0, 0, 0.1034)))
    parts.append(frame_link("wrist_camera"))
    parts.append(fixed("wrist_camera_joint", "hand", "wrist_camera", (0.06, 0, 0.04), (0, -0.35, -PI2)))
    return parts


def materials():
    return [f'  <material name="{n}"><color rgba="{f(c)}"/></material>' for n, c in COLOURS.items()]


def write(name, parts):
    with open(f"{name}.urdf", "w") as out:
        out.write(f'<?xml version="1.0"?>\n<!-- Generated by make_robots.py; edit that, not this. -->\n<robot name="{name}">\n')
        out.write("\n".join(materials() + parts))
        out.write("\n</robot>\n")


write("arm7", arm())

base = [
    box_link("base_link", 40.0, (0.5, 0.42, 0.25), (0, 0, 0.175), "blue"),
]
for side, y in (("left", 0.22), ("right", -0.22)):
    base.append(f'  <link name="{side}_wheel"><visual><origin rpy="{PI2} 0 0"/><geometry><cylinder radius="0.08" length="0.04"/></geometry>'
                f'<material name="black"/></visual></link>')
    base.append(fixed(f"{side}_wheel_joint", "base_link", f"{side}_wheel", (0, y, 0.08)))
base.append(box_link("mast", 2.0, (0.06, 0.06, 0.9), (0, 0, 0.45), "grey", collide=False))
base.append(fixed("mast_joint", "base_link", "mast", (-0.2, 0, 0.3)))
base.append(frame_link("head_camera"))
base.append(fixed("head_camera_joint", "mast", "head_camera", (0.05, 0, 0.9), (-PI2 - 0.5, 0, -PI2)))
write("mobile_arm", base + arm("base_link", (0.12, 0, 0.3)))
