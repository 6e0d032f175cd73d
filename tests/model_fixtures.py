"""Robot descriptions used by the model tests (plain dicts -> robot_from_dict)."""

from tacter_ctrl.robot_file import robot_from_dict


def elastica_rod(length_mm=100.0):
    """Uniform rod, no tendons, nearly inextensible and unshearable (Kirchhoff limit)."""
    return robot_from_dict({
        "name": "elastica",
        "tubes": [{"name": "rod", "length_mm": length_mm,
                   "section": {"type": "custom", "area_mm2": 1.0e4, "second_moment_mm4": 1.0,
                               "polar_moment_mm4": 2.0, "outer_radius_mm": 1.0},
                   "youngs_modulus_gpa": 100, "shear_modulus_gpa": 40, "tendons": []}],
    })


def multi_segment_rod():
    """One backbone, three tendons ending at 40, 70 and 100 mm, out of plane."""
    return robot_from_dict({
        "name": "multi_segment",
        "tubes": [{"name": "rod", "length_mm": 100,
                   "section": {"type": "tube", "outer_radius_mm": 2.0, "inner_radius_mm": 1.9},
                   "youngs_modulus_gpa": 60, "shear_modulus_gpa": 23,
                   "tendons": [
                       {"name": "a", "offset_mm": 1.8, "angle_deg": 0, "end_mm": 40},
                       {"name": "b", "offset_mm": 1.8, "angle_deg": 120, "end_mm": 70},
                       {"name": "c", "offset_mm": 1.5, "angle_deg": 250}]}],
    })


def stack(n_tubes: int):
    """Stacks of 1, 2 and 3 tubes with out-of-plane tendons and rotations allowed."""
    tubes = [{"name": "t0", "length_mm": 30, "rigid_length_mm": 100,
              "section": {"type": "notched_tube", "outer_radius_mm": 1.97,
                          "inner_radius_mm": 1.60, "notch_depth_mm": 2.93},
              "youngs_modulus_gpa": 84, "shear_modulus_gpa": 28.8,
              "tendons": [{"name": "t0_a", "tendon_radius_mm": 0.08, "angle_deg": 0},
                          {"name": "t0_b", "offset_mm": 1.0, "angle_deg": 90, "end_mm": 20}]}]
    if n_tubes >= 2:
        tubes.append({"name": "t1", "length_mm": 60, "translation_mm": [0, 30],
                      "rotation_deg": [-180, 180],
                      "section": {"type": "spine_rods", "rod_radius_mm": 0.115, "rod_count": 2,
                                  "outer_radius_mm": 1.51, "inner_radius_mm": 0.45,
                                  "rod_offset_mm": 0.4},
                      "youngs_modulus_gpa": 100, "shear_modulus_gpa": 28.8,
                      "tendons": [{"name": "t1_l", "offset_mm": 0.725, "angle_deg": 0},
                                  {"name": "t1_r", "offset_mm": 0.725, "angle_deg": 180},
                                  {"name": "t1_m", "offset_mm": 0.6, "angle_deg": 60,
                                   "end_mm": 45}]})
    if n_tubes >= 3:
        tubes.append({"name": "t2", "length_mm": 80, "translation_mm": [0, 20],
                      "rotation_deg": [-180, 180],
                      "section": {"type": "tube", "outer_radius_mm": 0.6,
                                  "inner_radius_mm": 0.5},
                      "youngs_modulus_gpa": 60, "shear_modulus_gpa": 23,
                      "tendons": [{"name": "t2_a", "offset_mm": 0.5, "angle_deg": 30,
                                   "max_tension_n": 2.0}]})
    return robot_from_dict({"name": f"stack{n_tubes}", "tubes": tubes})


def tdcr(segments, backbone_radius=0.7e-3, youngs_modulus=54e9, poisson_ratio=0.3,
         length=None, max_tension=20.0, name="tdcr"):
    """Single-backbone tendon-driven continuum robot built directly (no robot file).

    segments : list of (end m, [(offset m, angle rad), ...]) -- tendons ending at each
    segment's end. Tendons may lie far outside the backbone (spacer disks). G = E / (2 (1+nu)).
    """
    import math

    from tacter_ctrl.robot import Robot, Tendon, Tube
    from tacter_ctrl.sections import SolidRod

    length = max(end for end, _ in segments) if length is None else length
    tendons = []
    for k, (end, routed) in enumerate(segments):
        for j, (offset, angle) in enumerate(routed):
            tendons.append(Tendon(name=f"s{k}t{j}", offset=offset, angle=angle, end=end,
                                  radius=0.1e-3, youngs_modulus=75e9, free_length=0.0,
                                  max_tension=max_tension, max_stroke=0.05))
    tube = Tube(name="backbone", length=length, section=SolidRod(backbone_radius),
                youngs_modulus=youngs_modulus,
                shear_modulus=youngs_modulus / (2 * (1 + poisson_ratio)),
                tendons=tuple(tendons))
    del math
    return Robot(name=name, tubes=(tube,))


def issue17_tdcr():
    """Issue 17's case: 0.4 m nitinol backbone r 0.7 mm, E 54 GPa, G = E / 2.6, six tendons
    on 10 mm spacer disks, three ending at 0.2 m (0, 120, 240 deg), three at the tip
    (60, 180, 300 deg)."""
    import math

    d = math.radians
    return tdcr([(0.2, [(10e-3, d(0)), (10e-3, d(120)), (10e-3, d(240))]),
                 (0.4, [(10e-3, d(60)), (10e-3, d(180)), (10e-3, d(300))])])
