"""Limits of the feasibility tests (short, so the set stays within minutes on 2 cores)."""

#: OMPL time limit per query in the tests, s.
TIME_LIMIT = 1.0
#: Wall-clock limit per query in the fault tests, s (a hang is cut after this; real queries,
#: the first of a worker building its model and checker, take 1-5 s on a loaded machine).
HANG_TIMEOUT = 10.0
#: Wall-clock limit per query where the healthy queries are stand-ins that answer at once
#: (the fault tests of the default run): only the faults themselves need the time, s.
FAULT_TIMEOUT = 2.0
#: The same on the process pool: the driver charges a query whose worker died as "timeout"
#: when it has been in flight past its deadline, and in flight starts at submission, so the
#: spawn of the pool's workers (2-4 s on a loaded 2-core machine) must fit in it, s.
POOL_FAULT_TIMEOUT = 6.0
#: Shipped targets known reachable (planned) in the typical and narrow phantoms.
PLANNED_TARGETS = ("sphenoid_ostium", "sphenoid_sinus_center", "sellar_face")
#: Box of two points inside the sphenoid sinus (mm): grid:...:2,1,1
SINUS_BOX = "grid:-2,-70,31:2,-70,31:2,1,1"
