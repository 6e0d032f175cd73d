"""Hardware layer: rig and tracker interfaces, simulated rig, serial rig, safety, telemetry.

Importing this package is cheap; import the submodules you need::

    from hardware.sim_rig import SimulatedRig            # default rig (simulator)
    from hardware.sim_tracker import SimulatedTracker
    from hardware.serial_rig import SerialRig            # bench rig over a serial port
    from hardware.ndi import AuroraTracker               # NDI Aurora (scikit-surgerynditracker)
    from hardware.interfaces import Rig, Tracker
    from hardware.frames import RigFrame, TrackerFrame, FaultEvent
    from hardware import conversions                     # counts <-> m, signal -> tension

Wire protocol: ``hardware/PROTOCOL.md``.
"""
