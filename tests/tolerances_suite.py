"""Limits of the test suite itself."""

#: Longest a single default-run test may take (set-up + call + tear-down), s. The default run
#: has to finish within 3 minutes on a 2-core machine with cold caches; one test above this
#: would take a ninth of it. Longer cases are marked ``slow`` (issue 16).
SLOWEST_DEFAULT_TEST_S = 20.0
