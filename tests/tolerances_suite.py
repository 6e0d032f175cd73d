"""Limits of the test suite itself."""

#: Longest a single default-run test may take (set-up + call + tear-down), s. The default run
#: has to finish within 3 minutes on a 2-core machine with cold caches; one test above this
#: would take a sixth of it. Longer cases are marked ``slow`` (issue 16). 30 s, not the 20 s
#: it was: issue 13 puts its bench chain in the default run (``test_bench_e2e.py::
#: test_run_on_a_phantom_over_the_bench_matches_in_process``: the emulator, ``tacter run``
#: over the serial link and OpenIGTLink in real time, then the same plan in process), which
#: takes 17 s alone and 20-27 s beside two other workers; every other test stays under 13 s.
SLOWEST_DEFAULT_TEST_S = 30.0
