"""OpenIGTLink bridge to 3D Slicer (pyigtl client, loopback by default).

Slicer runs the OpenIGTLink server (OpenIGTLinkIF module, port 18944); this is the client::

    with IGTLBridge(port=18944) as br:          # 127.0.0.1 unless told otherwise
        br.send_state(tip_pose, backbone)       # TRANSFORM + POINT, never blocks (wait=False)
        for p in br.poll_targets():             # POINT messages from Slicer -> (3,) m targets
            session.set_target(p)

Out (every call of :meth:`IGTLBridge.send_state`):

* ``TACTER_Tip`` TRANSFORM: tip pose (4, 4), translation in mm (Slicer's unit);
* ``TACTER_Shape`` POINT: the backbone nodes (every ``node_stride``-th, and the tip) as a
  point list in mm, names ``n000``, ``n001``, ... (pyigtl cannot receive POLYDATA, so the
  shape is not sent as a mesh; a POINT list shows as a markups curve in Slicer).

In: every POINT message whose device name is in ``target_devices`` (default ``TACTER_Target``)
becomes target points (its first point, or every point with ``all_points``), mm -> m.

Frames: Slicer works in the anatomy (scenario) frame; give ``anatomy_T_base`` (4, 4) (the
scenario's entry pose at zero insertion and roll) and the bridge maps base-frame states out and
anatomy-frame targets back in. Without it both sides are the base frame.
A dead or missing server never blocks the control loop: sends are queued (pyigtl drops the
oldest beyond 100), :attr:`connected` says whether Slicer is there.

Bad input from the link never reaches the terminal: pyigtl's own client prints a traceback to
stderr for every malformed message (garbling the teleop screen) and waits 5 s for a body its
header announces. Our client (:mod:`hardware.igtl_link`, shared with the OpenIGTLink
tracker) logs to the ``tacter.igtl`` logger
instead, skips a message whose body does not unpack (counted in :attr:`IGTLBridge.malformed`),
drops the connection (and reconnects) on a header it cannot parse or one that announces a body
over :data:`MAX_BODY_BYTES`, and gives up on a stalled body after :data:`BODY_TIMEOUT_S`.
"""

from __future__ import annotations

import numpy as np

from hardware.igtl_link import (  # noqa: F401 - the limits are part of this module's API
    BODY_TIMEOUT_S,
    MAX_BODY_BYTES,
    guarded_client_class,
    logger,
    pyigtl_module,
)
from tacter_ctrl.errors import TacterError

__all__ = ["IGTLBridge", "IGTLError"]


class IGTLError(TacterError):
    """OpenIGTLink unavailable (pyigtl missing) or bad message content."""


def _pyigtl():
    return pyigtl_module(IGTLError)


class IGTLBridge:
    """pyigtl client streaming the robot to Slicer and taking target points from it.

    Parameters
    ----------
    host : str (default loopback); port : int (Slicer's default 18944).
    anatomy_T_base : (4, 4) float or None; node_stride : int (backbone subsampling);
    target_devices : tuple of POINT device names read as targets; all_points : bool.
    prefix : str, device-name prefix of what is sent.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 18944, anatomy_T_base=None,
                 node_stride: int = 4, target_devices=("TACTER_Target",),
                 all_points: bool = False, prefix: str = "TACTER"):
        if not (0 < int(port) < 65536):
            raise IGTLError(f"OpenIGTLink port must be 1..65535, got {port}")
        self.host, self.port = str(host), int(port)
        T = np.eye(4) if anatomy_T_base is None else np.asarray(anatomy_T_base, dtype=float)
        if T.shape != (4, 4):
            raise IGTLError(f"anatomy_T_base must be (4, 4), got {T.shape}")
        self.T = T
        self.node_stride = max(1, int(node_stride))
        self.target_devices = tuple(target_devices)
        self.all_points = bool(all_points)
        self.prefix = prefix
        self.client = None
        self.sent = 0
        self.received = 0

    # -- lifecycle ---------------------------------------------------------------------------
    def connect(self) -> IGTLBridge:
        """Start the client thread (it connects, and reconnects, in the background)."""
        if self.client is None:
            cls = guarded_client_class(error=IGTLError)
            self.client = cls(host=self.host, port=self.port, start_now=True)
        return self

    def close(self) -> None:
        if self.client is not None:
            self.client.stop()
            self.client = None

    def __enter__(self) -> IGTLBridge:
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self.client is not None and bool(self.client.is_connected())

    @property
    def malformed(self) -> int:
        """Messages from the link that did not unpack and were skipped (logged)."""
        return 0 if self.client is None else self.client.malformed

    @property
    def dropped(self) -> int:
        """Connections dropped for an unreadable, oversize or stalled message (logged)."""
        return 0 if self.client is None else self.client.dropped

    # -- out ---------------------------------------------------------------------------------
    def _to_anatomy(self, P: np.ndarray) -> np.ndarray:
        return P @ self.T[:3, :3].T + self.T[:3, 3]

    def messages(self, tip_pose, backbone=None) -> list:
        """The pyigtl messages for one state: tip pose (4, 4) m (base frame), backbone
        (n, 3) m (base frame) or None."""
        ig = _pyigtl()
        pose = np.asarray(tip_pose, dtype=float)
        if pose.shape != (4, 4):
            raise IGTLError(f"tip_pose must be (4, 4), got {pose.shape}")
        M = self.T @ pose
        M = M.copy()
        M[:3, 3] *= 1e3
        out = [ig.TransformMessage(M, device_name=f"{self.prefix}_Tip")]
        if backbone is not None:
            P = np.asarray(backbone, dtype=float)
            if P.ndim != 2 or P.shape[1] != 3:
                raise IGTLError(f"backbone must be (n, 3), got {P.shape}")
            idx = list(range(0, len(P), self.node_stride))
            if idx[-1] != len(P) - 1:
                idx.append(len(P) - 1)
            Q = self._to_anatomy(P[idx]) * 1e3
            out.append(ig.PointMessage(positions=Q, names=[f"n{i:03d}" for i in range(len(Q))],
                                       device_name=f"{self.prefix}_Shape"))
        return out

    def send_state(self, tip_pose, backbone=None) -> int:
        """Queue the tip TRANSFORM and the shape POINT list (never waits). Returns the count."""
        if self.client is None:
            raise IGTLError("call connect() before sending")
        msgs = self.messages(tip_pose, backbone)
        for m in msgs:
            self.client.send_message(m, wait=False)
        self.sent += len(msgs)
        return len(msgs)

    # -- in ----------------------------------------------------------------------------------
    def poll_targets(self) -> list[np.ndarray]:
        """Target points received since the last call, (3,) m each, base frame."""
        if self.client is None:
            return []
        out = []
        for msg in self.client.get_latest_messages():
            if getattr(msg, "message_type", getattr(msg, "_message_type", "")) != "POINT":
                continue
            if msg.device_name not in self.target_devices:
                continue
            P = np.atleast_2d(np.asarray(msg.positions, dtype=float)) * 1e-3
            if P.shape[1] != 3 or not np.all(np.isfinite(P)):
                continue
            if not self.all_points:
                P = P[:1]
            Rt = self.T[:3, :3].T
            for p in P:
                out.append(Rt @ (p - self.T[:3, 3]))
            self.received += len(P)
        return out
