"""OMPL planning of actuation sequences through anatomy, post-processing, time
parameterisation, plan reports, and batch feasibility studies (``planners.feasibility``)."""
