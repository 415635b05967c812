"""Generate humim's bundled models: ``humim/models/upper_body.urdf`` (a seated adult upper body) and
``humim/models/full_body.urdf`` (the same upper body standing on legs), H = 1.75 m.

Run ``python scripts/make_upper_body_urdf.py`` after editing; both URDFs are committed. The upper
body of full_body.urdf is written by the same code as upper_body.urdf: identical joint names, axes,
limits and segment lengths (tests/test_synth_people.py checks the frames at q = 0).

Conventions: root link ``pelvis`` at the world origin (the mid-point of the hip-joint centres),
z up, x forward, y left (REP 103). Every link frame is aligned with the world at q = 0 (arms
hanging, forearm in mid-position: thumb forward, palm medial; legs straight, feet flat, toes
forward). upper_body.urdf: the pelvis at the hip-joint centre height of the seated subject.
full_body.urdf: standing at q = 0, the soles at z = -0.530 H (the hip height) below the pelvis.

Segment lengths: Winter, "Biomechanics and Motor Control of Human Movement" (4th ed.,
2009), Fig. 4.1 (after Drillis & Contini 1966), as fractions of body height H: upper arm
0.186 H, forearm 0.146 H, hand 0.108 H, biacromial width 0.259 H, hip to shoulder 0.288 H;
hip (greater trochanter) height 0.530 H, knee 0.285 H, ankle 0.039 H (so thigh 0.245 H, shank
0.246 H), foot length 0.152 H, foot width 0.055 H. Hip-joint centres: 0.36 of the inter-ASIS
distance (taken as 0.24 m) from the midline, i.e. 14 % of it medial of each ASIS (Bell, Pedersen &
Brand, J. Biomech. 23:617, 1990). Segment masses: Winter (2009) Table 4.1.
Joint limits: American Academy of Orthopaedic Surgeons, "Joint Motion: Method of
Measuring and Recording" (1965), as tabulated in Greene & Heckman, "The Clinical
Measurement of Joint Motion" (AAOS 1994) and Norkin & White, "Measurement of Joint
Motion: A Guide to Goniometry" (5th ed., 2016). Clavicle (shoulder girdle) ranges
from Norkin & White (elevation 0-40 deg, depression 0-10 deg, protraction/retraction
0-25 deg); trunk (thoracolumbar) from AAOS: flexion 80, extension 25, lateral flexion 35,
rotation 45 deg. Legs (AAOS): hip flexion 120, extension 30, abduction 45, adduction 30, internal
and external rotation 45 deg; knee flexion 0-135 deg; ankle dorsiflexion 20, plantarflexion 50 deg;
foot (subtalar) inversion 35, eversion 15 deg.
"""

from __future__ import annotations

import math
from pathlib import Path
from xml.sax.saxutils import quoteattr

H = 1.75  # body height [m]
UPPER_ARM = 0.186 * H  # shoulder -> elbow, Winter / Drillis-Contini
FOREARM = 0.146 * H  # elbow -> wrist
HAND = 0.108 * H  # wrist -> fingertip
BIACROMIAL = 0.259 * H  # shoulder width
HIP_TO_SHOULDER = 0.288 * H  # 0.818 H - 0.530 H
SHOULDER_TO_CHIN = 0.052 * H  # 0.870 H - 0.818 H
HEAD_HEIGHT = 0.130 * H  # chin -> vertex
HIP_HEIGHT = 0.530 * H  # floor -> hip-joint centre (greater trochanter), Winter / Drillis-Contini
THIGH = (0.530 - 0.285) * H  # hip -> knee
SHANK = (0.285 - 0.039) * H  # knee -> ankle
ANKLE_HEIGHT = 0.039 * H  # floor -> ankle
FOOT_LENGTH = 0.152 * H  # heel -> toe tip
FOOT_WIDTH = 0.055 * H
HEEL_BEHIND_ANKLE = 0.05  # heel behind the ankle-joint centre [m]
HIP_HALF_WIDTH = 0.36 * 0.24  # hip-joint centre from the midline, Bell et al. (1990) [m]

D = math.radians

LIMB_MASS = {  # Winter (2009) Table 4.1, fraction of 75 kg body mass
    "thorax": 0.497 * 75 - 0.142 * 75,
    "skull": 0.081 * 75,
    "clavicle": 0.5,
    "upper_arm": 0.028 * 75,
    "forearm": 0.016 * 75,
    "hand": 0.006 * 75,
    "thigh": 0.100 * 75,
    "shank": 0.0465 * 75,
    "foot": 0.0145 * 75,
}

out: list[str] = []


def vec(v) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def link(name: str, *, mass: float | None = None, collisions: list[str] = ()) -> None:
    out.append(f'  <link name="{name}">')
    if mass is not None:
        i = mass * 0.01
        out.append(
            f'    <inertial><mass value="{mass:.4g}"/><origin xyz="0 0 0"/>'
            f'<inertia ixx="{i:.4g}" iyy="{i:.4g}" izz="{i:.4g}" ixy="0" ixz="0" iyz="0"/></inertial>'
        )
    for c in collisions:
        out.append(f"    <collision>{c}</collision>")
        out.append(f"    <visual>{c}</visual>")
    out.append("  </link>")


def cylinder(p0, p1, radius: float) -> str:
    """Cylinder between p0 and p1 (link frame); URDF cylinders lie along their local z."""
    dx, dy, dz = (b - a for a, b in zip(p0, p1, strict=True))
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    mid = [(a + b) / 2 for a, b in zip(p0, p1, strict=True)]
    # rotation taking z to the segment direction (pitch about y, then yaw about z)
    pitch = math.atan2(math.hypot(dx, dy), dz)
    yaw = math.atan2(dy, dx)
    return (
        f'<origin xyz="{vec(mid)}" rpy="0 {pitch:.6g} {yaw:.6g}"/>'
        f'<geometry><cylinder radius="{radius:.4g}" length="{length:.4g}"/></geometry>'
    )


def sphere(c, radius: float) -> str:
    return f'<origin xyz="{vec(c)}"/><geometry><sphere radius="{radius:.4g}"/></geometry>'


def box(c, size) -> str:
    return f'<origin xyz="{vec(c)}"/><geometry><box size="{vec(size)}"/></geometry>'


def joint(name, parent, child, axis, lo_deg, hi_deg, xyz=(0, 0, 0), comment: str = "") -> None:
    if comment:
        out.append(f"  <!-- {comment} -->")
    out.append(
        f'  <joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{vec(xyz)}" rpy="0 0 0"/><axis xyz="{vec(axis)}"/>'
        f'<limit lower="{D(lo_deg):.6f}" upper="{D(hi_deg):.6f}" effort="100" velocity="6"/></joint>'
    )


def ball(side: str, s: float, name: str, parent: str, child: str, xyz, flexion, abduction, rotation) -> None:
    """A 3-DoF joint (flexion about -y, abduction about +-x, internal rotation about -+z) from ``parent``
    to ``child`` through the virtual links ``<side>_<name>_v1``, ``_v2``; ranges (lo, hi) in deg."""
    (f0, f1), (a0, a1), (r0, r1) = flexion, abduction, rotation
    joint(f"{side}_{name}_flexion", parent, f"{side}_{name}_v1", (0, -1, 0), f0, f1, xyz,
          f"{side} {name} flexion(+)/extension(-), AAOS {f1}/{-f0} deg")
    link(f"{side}_{name}_v1")
    joint(f"{side}_{name}_abduction", f"{side}_{name}_v1", f"{side}_{name}_v2", (s, 0, 0), a0, a1,
          comment=f"{side} {name} abduction(+)/adduction(-), AAOS {a1}/{-a0} deg")
    link(f"{side}_{name}_v2")
    joint(f"{side}_{name}_rotation", f"{side}_{name}_v2", child, (0, 0, -s), r0, r1,
          comment=f"{side} {name} internal(+)/external(-) rotation, AAOS {r1}/{-r0} deg")


def fixed(name, parent, xyz) -> None:
    """A massless marker link (keypoint frame) rigidly attached to ``parent``."""
    link(name)
    out.append(
        f'  <joint name="{name}_fixed" type="fixed"><parent link="{parent}"/><child link="{name}"/>'
        f'<origin xyz="{vec(xyz)}" rpy="0 0 0"/></joint>'
    )


HEADER_SEATED = (
    "<!-- Seated adult upper body for humim (H = 1.75 m), generated by scripts/make_upper_body_urdf.py.\n"
    "     Segment lengths: Winter, Biomechanics and Motor Control of Human Movement, 4th ed. (2009),\n"
    "     Fig. 4.1 after Drillis & Contini (1966): upper arm 0.186 H, forearm 0.146 H, hand 0.108 H,\n"
    "     biacromial width 0.259 H, hip to shoulder 0.288 H; segment masses from Winter Table 4.1.\n"
    "     Joint limits: AAOS, Joint Motion: Method of Measuring and Recording (1965), as tabulated in\n"
    "     Greene & Heckman, The Clinical Measurement of Joint Motion (AAOS 1994) and Norkin & White,\n"
    "     Measurement of Joint Motion (5th ed., 2016); each joint's comment gives its range.\n"
    "     Root link 'pelvis' at the hip-joint centre of the seated subject; z up, x forward, y left;\n"
    "     all link frames aligned with the world at q = 0 (arms hanging, forearm mid-position). -->"
)
HEADER_FULL = (
    "<!-- Standing adult full body for humim (H = 1.75 m), generated by scripts/make_upper_body_urdf.py.\n"
    "     The upper body is upper_body.urdf's (same joints, axes, limits, segment lengths), plus legs:\n"
    "     hip 3 DoF, knee, ankle 2 DoF. Segment lengths: Winter, Biomechanics and Motor Control of Human\n"
    "     Movement, 4th ed. (2009), Fig. 4.1 after Drillis & Contini (1966): upper arm 0.186 H, forearm\n"
    "     0.146 H, hand 0.108 H, biacromial width 0.259 H, hip to shoulder 0.288 H, hip height 0.530 H,\n"
    "     thigh 0.245 H, shank 0.246 H, ankle height 0.039 H, foot length 0.152 H; hip-joint centres 0.36 of\n"
    "     a 0.24 m inter-ASIS distance from the midline (Bell, Pedersen & Brand 1990); segment masses from\n"
    "     Winter Table 4.1. Joint limits: AAOS, Joint Motion: Method of Measuring and Recording (1965), as\n"
    "     tabulated in Greene & Heckman, The Clinical Measurement of Joint Motion (AAOS 1994) and Norkin &\n"
    "     White, Measurement of Joint Motion (5th ed., 2016); each joint's comment gives its range.\n"
    "     Root link 'pelvis' at the world origin (mid-point of the hip-joint centres); z up, x forward,\n"
    "     y left; all link frames aligned with the world at q = 0: standing, legs straight, feet flat,\n"
    "     the soles 0.530 H = 0.9275 m below the pelvis. -->"
)


def legs() -> None:
    """Hips (3 DoF), knees, ankles (2 DoF) and feet below the pelvis; frames <side>_hip, _knee, _ankle, _foot."""
    for side, s in (("left", 1.0), ("right", -1.0)):
        ball(side, s, "hip", "pelvis", f"{side}_thigh", (0, s * HIP_HALF_WIDTH, 0), (-30, 120), (-30, 45), (-45, 45))
        link(f"{side}_thigh", mass=LIMB_MASS["thigh"], collisions=[
            cylinder((0, 0, -0.03), (0, 0, -THIGH + 0.03), 0.075),
        ])
        fixed(f"{side}_hip", f"{side}_thigh", (0, 0, 0))
        joint(f"{side}_knee_flexion", f"{side}_thigh", f"{side}_shank", (0, 1, 0), 0, 135, (0, 0, -THIGH),
              f"{side} knee flexion, AAOS 0-135 deg")
        link(f"{side}_shank", mass=LIMB_MASS["shank"], collisions=[
            cylinder((0, 0, -0.02), (0, 0, -SHANK + 0.02), 0.052),
        ])
        fixed(f"{side}_knee", f"{side}_shank", (0, 0, 0))
        joint(f"{side}_ankle_flexion", f"{side}_shank", f"{side}_ankle_v", (0, -1, 0), -50, 20, (0, 0, -SHANK),
              f"{side} ankle dorsiflexion(+)/plantarflexion(-), AAOS 20/50 deg")
        link(f"{side}_ankle_v")
        joint(f"{side}_ankle_inversion", f"{side}_ankle_v", f"{side}_foot_link", (-s, 0, 0), -15, 35,
              comment=f"{side} foot inversion(+)/eversion(-), AAOS 35/15 deg")
        toe = FOOT_LENGTH - HEEL_BEHIND_ANKLE
        link(f"{side}_foot_link", mass=LIMB_MASS["foot"], collisions=[
            box((0.5 * (toe - HEEL_BEHIND_ANKLE), 0, 0.5 * (0.01 - ANKLE_HEIGHT)),  # sole on the floor
                (FOOT_LENGTH, FOOT_WIDTH, ANKLE_HEIGHT + 0.01)),
        ])
        fixed(f"{side}_ankle", f"{side}_foot_link", (0, 0, 0))
        fixed(f"{side}_foot", f"{side}_foot_link", (toe - 0.01, 0, -ANKLE_HEIGHT + 0.02))


def build(full_body: bool = False) -> str:
    """URDF text of the upper body, or with ``full_body`` of the standing full body."""
    out.clear()
    out.append('<?xml version="1.0"?>')
    out.append(HEADER_FULL if full_body else HEADER_SEATED)
    out.append(f"<robot name={quoteattr('humim_full_body' if full_body else 'humim_upper_body')}>")
    lumbar_z = 0.10  # L5/S1 above hip-joint centre
    shoulder_z = HIP_TO_SHOULDER - 0.02  # glenohumeral centre above the hip centre (0.484 m)
    neck_z = shoulder_z + 0.05  # C7 above the hip
    half_shoulder = BIACROMIAL / 2 - 0.027  # GH centre lies medial of the acromion
    link("pelvis", mass=0.142 * 75, collisions=[box((0, 0, 0.02), (0.20, 0.30, 0.14))])
    # trunk: 3 DoF at L5/S1 (AAOS thoracolumbar: flexion 80, extension 25, lateral 35, rotation 45)
    joint("lumbar_flexion", "pelvis", "lumbar_v1", (0, 1, 0), -25, 80, (0, 0, lumbar_z),
          "trunk flexion(+)/extension(-), AAOS 80/25 deg")
    link("lumbar_v1")
    joint("lumbar_lateral", "lumbar_v1", "lumbar_v2", (1, 0, 0), -35, 35, comment="trunk lateral flexion 35 deg")
    link("lumbar_v2")
    joint("lumbar_rotation", "lumbar_v2", "thorax", (0, 0, 1), -45, 45, comment="trunk rotation 45 deg")
    t_top = neck_z - lumbar_z
    link("thorax", mass=LIMB_MASS["thorax"], collisions=[
        box((-0.01, 0, 0.5 * t_top - 0.04), (0.21, 0.31, t_top - 0.05)),
    ])
    # neck: 3 DoF at C7 (AAOS cervical: flexion 45, extension 45, lateral 45, rotation 60-80 -> 70)
    joint("neck_flexion", "thorax", "neck_v1", (0, 1, 0), -45, 45, (-0.02, 0, t_top),
          "neck flexion(+)/extension(-), AAOS 45/45 deg")
    link("neck_v1")
    joint("neck_lateral", "neck_v1", "neck_v2", (1, 0, 0), -45, 45, comment="neck lateral flexion 45 deg")
    link("neck_v2")
    joint("neck_rotation", "neck_v2", "skull", (0, 0, 1), -70, 70, comment="neck rotation 70 deg")
    head_c = (0.025, 0, SHOULDER_TO_CHIN - 0.05 + 0.5 * HEAD_HEIGHT + 0.02)
    link("skull", mass=LIMB_MASS["skull"], collisions=[
        cylinder((0.0, 0, 0.0), (0.0, 0, 0.07), 0.05),  # neck
        cylinder((head_c[0], 0, head_c[2] - 0.035), (head_c[0], 0, head_c[2] + 0.035), 0.085),  # head
    ])
    fixed("neck", "thorax", (-0.02, 0, t_top))
    fixed("head", "skull", head_c)
    for side, s in (("left", 1.0), ("right", -1.0)):
        sc = (0.04, s * 0.02, t_top - 0.07)  # sternoclavicular joint
        gh = (-0.05, s * (half_shoulder - 0.02), shoulder_z - lumbar_z - sc[2])  # SC -> GH centre
        joint(f"{side}_clavicle_elevation", "thorax", f"{side}_clavicle_v", (s, 0, 0), -10, 40, sc,
              f"{side} shoulder girdle elevation(+)/depression(-), Norkin & White 40/10 deg")
        link(f"{side}_clavicle_v")
        joint(f"{side}_clavicle_protraction", f"{side}_clavicle_v", f"{side}_clavicle", (0, 0, -s), -25, 25,
              comment=f"{side} shoulder girdle protraction(+)/retraction(-), 25/25 deg")
        link(f"{side}_clavicle", mass=LIMB_MASS["clavicle"], collisions=[cylinder((0, 0, 0), gh, 0.03)])
        ball(side, s, "shoulder", f"{side}_clavicle", f"{side}_upper_arm", gh, (-60, 180), (-40, 180), (-90, 70))
        link(f"{side}_upper_arm", mass=LIMB_MASS["upper_arm"], collisions=[
            cylinder((0, 0, -0.02), (0, 0, -UPPER_ARM + 0.02), 0.05),
        ])
        fixed(f"{side}_shoulder", f"{side}_upper_arm", (0, 0, 0))
        joint(f"{side}_elbow_flexion", f"{side}_upper_arm", f"{side}_elbow_v", (0, -1, 0), 0, 150,
              (0, 0, -UPPER_ARM), f"{side} elbow flexion, AAOS 0-150 deg")
        link(f"{side}_elbow_v")
        joint(f"{side}_forearm_rotation", f"{side}_elbow_v", f"{side}_forearm", (0, 0, -s), -80, 80,
              comment=f"{side} forearm pronation(+)/supination(-) from mid-position, AAOS 80/80 deg")
        link(f"{side}_forearm", mass=LIMB_MASS["forearm"], collisions=[
            cylinder((0, 0, -0.02), (0, 0, -FOREARM + 0.01), 0.04),
        ])
        fixed(f"{side}_elbow", f"{side}_forearm", (0, 0, 0))
        joint(f"{side}_wrist_flexion", f"{side}_forearm", f"{side}_wrist_v", (-s, 0, 0), -70, 80,
              (0, 0, -FOREARM), f"{side} wrist flexion(+)/extension(-), AAOS 80/70 deg")
        link(f"{side}_wrist_v")
        joint(f"{side}_wrist_deviation", f"{side}_wrist_v", f"{side}_hand_link", (0, -1, 0), -30, 20,
              comment=f"{side} wrist radial(+)/ulnar(-) deviation, AAOS 20/30 deg")
        palm = (0, 0, -0.45 * HAND)
        link(f"{side}_hand_link", mass=LIMB_MASS["hand"], collisions=[
            box((0, 0, -0.4 * HAND), (0.085, 0.03, 0.7 * HAND)),
        ])
        fixed(f"{side}_wrist", f"{side}_hand_link", (0, 0, 0))
        fixed(f"{side}_hand", f"{side}_hand_link", palm)
    if full_body:
        legs()
    out.append("</robot>")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    models = Path(__file__).resolve().parents[1] / "humim" / "models"
    models.mkdir(parents=True, exist_ok=True)
    for name, full in (("upper_body.urdf", False), ("full_body.urdf", True)):
        (models / name).write_text(build(full))
        print(f"wrote {models / name}")
