# TACTER variant whose outer stroke-tension relation matches the paper's 7 mm outer stroke
# within the 7.7 N tension range (docs/model.md, "The outer robot"). Same as tacter.yaml
# except the outer tendon's effective modulus: the paper's section values bend the outer
# robot only ~5 deg at 7.7 N (0.27 mm of path shortening), so the other ~6.7 mm of the 7 mm
# stroke must be taken up along the tendon route (wire superelasticity, sheath and pulley
# compliance, slack). That compliance is lumped into the wire here. The bend per newton is
# unchanged: nothing in the literature chain supports a softer joint at these strains.
# Values marked ASSUMPTION are not in the paper; override them here for your robot.
name: tacter_compliant_route
assumptions:
  - "VARIANT of tacter.yaml: outer tendon effective modulus 10.25 GPa (ASSUMPTION: lumps the route compliance that makes 7 mm of stroke at 7.7 N; fitted, no source)"
  - "outer flexible length 30 mm (ASSUMPTION: not in the paper)"
  - "inner flexible length 60 mm (ASSUMPTION: not in the paper)"
  - "outer rigid shaft 150 mm (ASSUMPTION)"
  - "inner tendon wire radius 0.0635 mm from the paper's 0.127 mm OD nitinol tendons (the table's 0.002 mm looks like a typo)"
  - "tendon wire modulus 75 GPa (ASSUMPTION: austenitic nitinol)"
  - "linear densities estimated from the sections: nitinol 6450 kg/m^3, printed resin 1200 kg/m^3 (ASSUMPTION)"
  - "inner bending isotropic as in the paper (no rod_offset_mm given)"
tubes:                                   # outermost first
  - name: outer
    length_mm: 30                        # flexible length (ASSUMPTION)
    rigid_length_mm: 150                 # straight shaft behind it (ASSUMPTION)
    section: {type: notched_tube, outer_radius_mm: 1.97, inner_radius_mm: 1.60,
              notch_depth_mm: 2.93, notch_spacing_mm: 0.96, notch_width_mm: 1.96}
    youngs_modulus_gpa: 84
    shear_modulus_gpa: 28.8
    rotation_deg: [0, 0]                 # the whole robot turns by base roll
    linear_density_kg_per_m: 0.016
    tendons: [{name: outer, tendon_radius_mm: 0.08, angle_deg: 0, max_stroke_mm: 7,
               youngs_modulus_gpa: 10.25}]   # effective: 7.0 mm of stroke at 7.7 N (ASSUMPTION)
  - name: inner
    length_mm: 60                        # flexible length (ASSUMPTION)
    section: {type: spine_rods, rod_radius_mm: 0.115, rod_count: 2,
              outer_radius_mm: 1.51, inner_radius_mm: 0.45}
    youngs_modulus_gpa: 100
    shear_modulus_gpa: 28.8
    translation_mm: [0, 30]              # exposed length beyond the outer tip
    rotation_deg: [0, 0]                 # keyed to the outer tendon groove (paper: same bending plane)
    linear_density_kg_per_m: 0.0075
    tendons: [{name: inner_left, offset_mm: 0.725, angle_deg: 0, max_stroke_mm: 4},
              {name: inner_right, offset_mm: 0.725, angle_deg: 180, max_stroke_mm: 4}]
rig:                                     # actuation and sensing (parsed by hardware/)
  gear_ratio: 297.92                     # Pololu micro metal gearmotor
  encoder_counts_per_motor_rev: 12       # magnetic encoder, 4x decoding: 3575 counts per output turn
  lead_screw_pitch_mm: 0.6               # 0.168 um of tendon per count
  motor_max_speed_rpm: 100               # output shaft, no load, 6 V (ASSUMPTION from the 298:1 HP datasheet)
  max_acceleration_rpm_per_s: 400        # ASSUMPTION
  translation_travel_mm: 30
  axes: [outer, inner_left, inner_right, inner_translation, base_insertion, base_roll]
  base_stage: {insertion_travel_mm: [0, 40], insertion_lead_mm: 2.0, insertion_max_speed_mm_per_s: 5,
               roll_range_deg: [-180, 180], roll_counts_per_deg: 100, roll_max_speed_deg_per_s: 20}   # base stage (ASSUMPTION; +-180: the paper turns the robot for a full 360 deg workspace, and a +-90 stage would have to flip 180 deg where a corrected path passes the axis)
  tension_sensor: {gamma_deg: 52, range_n: 15, amplifier_gain: 13, lowpass_hz: 20,
                   sensitivity_mv_per_n: 12.24, offset_v: 0.25, noise_mv: 2.0,   # FSS015 0.12 mV/gf; pot-trimmed baseline; RMS at the amp output (ASSUMPTION)
                   sensors: [{axis: outer, offset_v: 0.25, gain_n_per_v: 6.2845},    # per-sensor calibration F = gain (V - offset)
                             {axis: inner_left, offset_v: 0.25, gain_n_per_v: 6.2845},
                             {axis: inner_right, offset_v: 0.25, gain_n_per_v: 6.2845}]}
  frame_rate_hz: 1000                    # device sensor-frame stream
  tendon_min_stroke_mm: -4.0             # tendon carriages may back off this far below taut zero (slack inner tendon pays out 1-3 mm at IH/IF)
  drive_train: {compliance_um_per_n: 25, backlash_um: 8, friction: 0.06, hysteresis_stroke_um: 40,
                time_constant_ms: 15, position_gain_per_s: 25}     # simulated rig (ASSUMPTION)
  safety: {heartbeat_timeout_ms: 200, frame_timeout_ms: 200, stall_time_ms: 300, stall_distance_um: 3,
           stall_error_um: 20, slack_stroke_mm: 1.0, slack_tension_n: 0.05, on_violation: clamp}
