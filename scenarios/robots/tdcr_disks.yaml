# A disk-routed tendon-driven continuum robot (TDCR): one nitinol backbone, spacer disks every
# 10 mm carrying six tendons 10 mm from the backbone, two segments of three tendons each.
# This is issue 17's two-segment six-tendon example; it shows how tendons outside the
# backbone's own radius are declared: `disk_radius_mm` on the section (the disks carry no
# load along the backbone; stiffness comes from the rod alone, tendons are checked against the
# disk, clearance uses the disk as the envelope). Disk spacing is not modelled: tendons are
# taken as continuously routed at their offset (fine when the disk pitch is small against
# the bending radius).
name: tdcr_disks
assumptions:
  - "all values illustrative (issue 17's example): 0.4 m backbone, r 0.7 mm, E 54 GPa, G = E / 2.6"
  - "disk radius 12 mm, tendon offset 10 mm (ASSUMPTION)"
tubes:
  - name: backbone
    length_mm: 400
    rigid_length_mm: 0
    section: {type: solid_rod, radius_mm: 0.7, disk_radius_mm: 12}
    youngs_modulus_gpa: 54
    shear_modulus_gpa: 20.769             # E / 2.6
    tendons:                             # first segment ends at 200 mm, second at the tip
      - {name: p0,   offset_mm: 10, angle_deg: 0,   end_mm: 200, max_tension_n: 20}
      - {name: p120, offset_mm: 10, angle_deg: 120, end_mm: 200, max_tension_n: 20}
      - {name: p240, offset_mm: 10, angle_deg: 240, end_mm: 200, max_tension_n: 20}
      - {name: d60,  offset_mm: 10, angle_deg: 60,  max_tension_n: 20}
      - {name: d180, offset_mm: 10, angle_deg: 180, max_tension_n: 20}
      - {name: d300, offset_mm: 10, angle_deg: 300, max_tension_n: 20}
