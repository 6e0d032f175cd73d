"""Test tolerances of the model, each with its reason. SI units."""

#: Closed form vs shooting without load (issue 2: 1 um). Both are exact for piecewise
#: constant strain (CF4 integrates constant twists exactly), so the real gap is round-off.
CLOSED_FORM_VS_SHOOTING_M = 1e-6

#: Elastica tip vs Bisshopp & Drucker / elliptic integrals, fraction of the length
#: (issue 2: 1e-4 L). CF4 at 1 mm steps on a 100 mm rod is far below this.
ELASTICA_REL = 1e-4

#: Independent solve_bvp (Rucker & Webster's explicit form, collocation at tol 1e-8) vs the
#: shooting solver with tip load: 1 um covers the collocation tolerance and the strain
#: solve's truncated Newton iteration (2 warm steps; quadratic, far below this).
BVP_AGREEMENT_M = 1e-6

#: AD Jacobian vs central finite differences (step 1e-6 of the input's scale):
#: truncation O(h^2) plus round-off / h, relative to the column norm.
JACOBIAN_FD_REL = 1e-4

#: Small-load cantilever vs P L^3 / 3 E I: the geometric nonlinearity at P L^2 / EI = 1e-3
#: is ~1e-4 relative; shear and extension are negligible with the stiff section used.
LINEAR_BEAM_REL = 5e-4

#: Section properties vs a 2000 x 2000 (spine rods: 2500 x 2500) midpoint quadrature of the
#: cross-section: its boundary error is O(1/n) of the area, a few 1e-4 here.
SECTION_QUADRATURE_REL = 2e-3

#: General TDCRs (large offsets, large deflections) vs the independent Rucker-Webster
#: shooting (DOP853 at rtol 1e-8, root residual 1e-9): issue 17 asks for 1e-3 mm. Both sides
#: are ~1e-8 mm apart in practice (CF4 at 2 mm steps on 0.15-0.4 m robots).
TDCR_ORACLE_M = 1e-6

#: Base total wrench (backbone + tendons) vs the tip load moved to the base: the shooting
#: residual is 1e-10 of the moment scale; integration round-off adds a little.
GLOBAL_EQUILIBRIUM_REL = 1e-8
