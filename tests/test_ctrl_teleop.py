"""Teleoperation: scripted session moves the tip as commanded and holds on input timeout;
virtual fixture slows then stops at a margin; keyboard mapping; terminal UI under a pty."""

import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from tolerances_ctrl import (
    TELEOP_DIRECTION_COS,
    TELEOP_DISPLACEMENT_M,
    TELEOP_DISTANCE_RANGE,
    TELEOP_HOLD_DRIFT_M,
)

from hardware.sim_rig import SimulatedRig
from hardware.sim_tracker import SimulatedTracker
from tacter_ctrl.control.teleop import (
    GamepadInput,
    InputSource,
    KeyboardInput,
    ScriptedInput,
    TeleopError,
    TeleopOptions,
    TeleopSession,
)
from tacter_ctrl.errors import InputError


@pytest.fixture(scope="module")
def env(robot, model, rig_cfg):
    return robot, model, rig_cfg


def _start(cfg):
    start = dict.fromkeys(cfg.axis_names, 0.0)
    start["inner_translation"] = 20e-3
    start["inner_left"] = 1.5e-3
    return start


def _session_log(env, segments, clearance=None, settle=0.6):
    robot, model, cfg = env
    log = []
    with SimulatedRig(robot, cfg, seed=0, initial_positions=_start(cfg)) as rig, \
            SimulatedTracker(rig, seed=1) as tr:
        s = TeleopSession(rig, model, tr, source=ScriptedInput(segments), clearance=clearance)
        s.start(settle=settle)
        s.run(on_tick=lambda st: log.append((st.t, st.tip_true.copy(), st.holding, st.reason,
                                             st.scale, st.clearance)))
    t = np.array([x[0] for x in log])
    return t - t[0], np.array([x[1] for x in log]), log, s


def _at(t, P, when):
    return P[min(int(np.searchsorted(t, when)), len(t) - 1)]


def test_scripted_session_moves_as_commanded_and_holds(env):
    v = 1e-3
    t, P, log, s = _session_log(env, [(0.0, 1.0, (v, 0.0, 0.0)), (2.2, 3.0, (0.0, 0.0, v))])
    # segment 1: +x at 1 mm/s for 1 s (the bending direction at roll 0)
    d1 = _at(t, P, 1.3) - _at(t, P, 0.0)
    lo, hi = TELEOP_DISTANCE_RANGE
    assert lo * 1e-3 <= np.linalg.norm(d1) <= hi * 1e-3, d1
    assert d1[0] / np.linalg.norm(d1) >= TELEOP_DIRECTION_COS, d1
    # input stops at 1.0 s: after the 0.3 s timeout the session holds and the tip stays
    k_hold = [i for i, x in enumerate(log) if x[2]]
    assert k_hold and t[k_hold[0]] == pytest.approx(1.3, abs=0.02)
    drift = np.linalg.norm(_at(t, P, 2.15) - _at(t, P, 1.5))
    assert drift <= TELEOP_HOLD_DRIFT_M, drift
    # segment 2: +z (inner translation) for 0.8 s
    d2 = _at(t, P, 3.0) - _at(t, P, 2.2)
    assert 0.5 * 0.8e-3 <= np.linalg.norm(d2) <= 1.5 * 0.8e-3, d2
    assert d2[2] / np.linalg.norm(d2) >= TELEOP_DIRECTION_COS, d2
    assert s.quit and not s.faults


class _SlowHost(SimulatedRig):
    """A host whose ticks take ``factor`` times the nominal tick (a loaded machine, a serial
    round trip): every ``wait`` lets ``factor`` times as much rig time pass."""

    factor = 1.0

    def wait(self, seconds):
        super().wait(seconds * self.factor)


@pytest.mark.parametrize("factor", [1, 5])
def test_scripted_advance_moves_the_commanded_distance_at_any_tick_rate(env, factor):
    """+z at 1 mm/s for 1.5 s moves the desired tip 1.5 mm (to a tick of the command) and the
    true tip 1.5 mm (within the estimator's error) whether the ticks come at the nominal
    200 Hz or 5x slower: teleop integrates over the rig time between ticks."""
    robot, model, cfg = env
    v, t0, t1 = 1e-3, 0.2, 1.7
    rig = _SlowHost(robot, cfg, seed=0, initial_positions=_start(cfg))
    rig.factor = factor
    log = []
    with rig, SimulatedTracker(rig, seed=1) as tr:
        s = TeleopSession(rig, model, tr, source=ScriptedInput([(t0, t1, (0.0, 0.0, v))],
                                                               quit_at_end=False))
        s.start(settle=0.4)
        s.run(duration=2.3, on_tick=lambda st: log.append(
            (st.t, st.tip_true.copy(), st.desired.copy(), st.holding)))
    t = np.array([x[0] for x in log])
    t = t - t[0]
    P, D = np.array([x[1] for x in log]), np.array([x[2] for x in log])
    tick = factor * s.dt
    assert np.median(np.diff(t)) == pytest.approx(tick, rel=1e-6)     # the forced rate
    assert s.long_ticks == 0
    want = np.array([0.0, 0.0, v * (t1 - t0)])
    k0 = int(np.searchsorted(t, t0))
    np.testing.assert_allclose(D[-1] - D[k0 - 1], want, atol=v * tick + 1e-9)
    moved = P[t >= 2.0].mean(axis=0) - P[t < t0].mean(axis=0)
    assert np.linalg.norm(moved - want) <= TELEOP_DISPLACEMENT_M, moved
    # the script ends the motion at t1; nothing comes after it: hold after the timeout
    k_hold = [i for i, x in enumerate(log) if x[3] and t[i] > t0]
    assert k_hold and t[k_hold[0]] == pytest.approx(t1 + s.o.input_timeout,
                                                 abs=2 * tick + 1e-6)   # float edges


def test_a_stalled_tick_integrates_at_most_max_tick(env):
    """A host stall (one wait of 1 s of rig time) counts as ``max_tick`` s: the desired tip
    and every axis step at most what the lead and the speed limits allow in it."""
    robot, model, cfg = env
    v = np.array([0.0, 0.0, 5e-3])                          # the speed cap, +z
    with _SlowHost(robot, cfg, seed=0, initial_positions=_start(cfg)) as rig, \
            SimulatedTracker(rig, seed=1) as tr:
        s = TeleopSession(rig, model, tr, source=ScriptedInput([(0.0, 10.0, tuple(v))]))
        s.start(settle=0.2)
        assert s.tick() and s.tick()
        rig.factor = 1.0 / s.dt                               # this tick's wait: 1 s
        assert s.tick()
        rig.factor = 1.0
        p0, a0 = s.p_des.copy(), s.loop.command
        assert s.tick()
        assert np.linalg.norm(s.p_des - p0) <= np.linalg.norm(v) * s.o.max_tick + 1e-12
        ctl = s.loop.controller
        step = np.abs(s.loop.command - a0)
        assert np.all(step <= ctl.o.speed_fraction * ctl.vmax * s.o.max_tick + 1e-12), step
        assert s.tick_dt == s.o.max_tick and s.long_ticks == 1


@pytest.mark.parametrize("factor", [1, 5])
def test_an_ik_target_is_approached_at_the_speed_limits_in_rig_time(env, factor):
    """A target point (Slicer / ``set_target``): the feed-forward ramps every axis toward the
    IK's axis targets at ``speed_fraction`` of its speed limit per second of rig time, at the
    nominal tick and at a 5x slower one (it ramped 5x slower there)."""
    robot, model, cfg = env
    rig = _SlowHost(robot, cfg, seed=0, initial_positions=_start(cfg))
    rig.factor = factor
    with rig, SimulatedTracker(rig, seed=1) as tr:
        s = TeleopSession(rig, model, tr, source=ScriptedInput([(0.0, 100.0, (0, 0, 0))]))
        s.start(settle=0.2)
        assert s.set_target(s.loop.estimated_tip() + np.array([0.0, 0.0, 1e-3]))
        ctl = s.loop.controller
        cap = ctl.o.speed_fraction * ctl.vmax                  # (n_axes,) per s
        gap, ff0, t0 = np.abs(s.a_goal - s._ff), s._ff.copy(), rig.now()
        for _ in range(int(round(0.3 / (factor * s.dt)))):
            assert s.tick()
        span = rig.now() - t0
    ramping = gap > cap * (span + factor * s.dt)
    assert ramping.sum() >= 2, gap                    # axes still on their way: at the limit
    # every tick integrates the rig time since the previous one: exactly cap x span
    np.testing.assert_allclose(np.abs(s._ff - ff0)[ramping], cap[ramping] * span, rtol=1e-6)


def test_clearance_fixture_slows_then_stops(env):
    """A wall 1.5 mm ahead of the tip in +x: the step scale falls inside ``slow_clearance``
    and the tip stops before the margin (clearance never below the stop level)."""
    robot, model, cfg = env
    from tacter_ctrl.model.rig_space import TipKinematics

    kin = TipKinematics.from_rig_config(model, cfg)
    a0 = np.array([_start(cfg)[n] for n in cfg.axis_names])
    wall_x = kin.tip(a0)[0] + 1.5e-3

    def clearance(a):
        return wall_x - kin.tip(np.asarray(a))[0]          # margin slack, m

    t, P, log, _ = _session_log(env, [(0.0, 4.0, (1e-3, 0.0, 0.0))], clearance=clearance)
    scales = np.array([x[4] for x in log])
    slack = np.array([x[5] for x in log])
    reasons = [x[3] for x in log]
    assert "clearance" in reasons
    assert scales[slack < 0.5e-3].max() < 0.5                 # slowed near the margin
    moved = P[-1][0] - P[0][0]
    assert moved < 1.5e-3 + 0.3e-3                            # stopped at the wall (+EM noise)
    assert slack.min() >= -0.05e-3                            # model never crosses the margin
    # free motion for 4 s at 1 mm/s would have gone about 4 mm
    assert moved > 0.5e-3


def test_keyboard_mapping_and_sources():
    pressed = [["d"], [], ["w", "d"], ["+"], ["c"], [" "], ["q"]]
    kb = KeyboardInput(lambda: pressed.pop(0), speed=1e-3)
    assert isinstance(kb, InputSource)
    c = kb.poll(0.0)
    assert np.allclose(c.velocity, (1e-3, 0, 0)) and c.frame == "base"
    assert kb.poll(0.1) is None
    c = kb.poll(0.2)
    assert np.allclose(c.velocity, np.array([1, 1, 0]) / np.sqrt(2) * 1e-3)
    kb.poll(0.3)
    assert kb.speed == pytest.approx(1.5e-3)
    kb.poll(0.4)
    assert kb.frame == "camera"
    assert np.allclose(kb.poll(0.5).velocity, 0.0)
    assert kb.poll(0.6).quit
    with pytest.raises(InputError, match="t0 < t1"):
        ScriptedInput([(1.0, 0.5, (0, 0, 0))])
    with pytest.raises(TeleopError, match="not implemented"):
        GamepadInput()


def test_script_file_and_bad_file(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(json.dumps([{"t0_s": 0, "t1_s": 1, "velocity_mm_s": [2, 0, 0]}]))
    src = ScriptedInput.from_file(f)
    assert np.allclose(src.poll(5.0).velocity, (2e-3, 0, 0))
    assert src.poll(6.5).quit
    bad = tmp_path / "b.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="teleop script"):
        ScriptedInput.from_file(bad)


def test_teleop_needs_a_tracker(env):
    robot, model, cfg = env
    with SimulatedRig(robot, cfg, seed=0) as rig, pytest.raises(TeleopError, match="tracker"):
        TeleopSession(rig, model, None)
    with SimulatedRig(robot, cfg, seed=0) as rig, SimulatedTracker(rig) as tr, \
            pytest.raises(TeleopError, match="max_tick"):
        TeleopSession(rig, model, tr, options=TeleopOptions(max_tick=0.0))


@pytest.mark.integration
def test_terminal_ui_under_a_pty(tmp_path):
    """``tacter teleop`` draws its curses UI on a pseudo-terminal, takes keys, quits on q."""
    env_vars = dict(os.environ, TACTER_CODEGEN="0", TERM="xterm", LINES="30", COLUMNS="110")
    pid, fd = pty.fork()
    if pid == 0:       # child: the CLI on the pty
        os.execve(sys.executable, [sys.executable, "-m", "tacter_ctrl.cli.main", "teleop",
                                   "--duration", "20"], env_vars)
    out = b""
    sent = False
    t0 = time.time()
    try:
        while time.time() - t0 < 150:
            r, _, _ = select.select([fd], [], [], 0.5)
            if r:
                try:
                    chunk = os.read(fd, 65536)
                except OSError:
                    break
                if not chunk:
                    break
                out += chunk
            if not sent and b"tracking error" in out:
                time.sleep(0.5)
                os.write(fd, b"dddd")
                time.sleep(0.5)
                os.write(fd, b"q")
                sent = True
    finally:
        _, status = os.waitpid(pid, 0)
    text = out.decode(errors="replace")
    assert "TACTER teleop" in text and "clearance" in text and "tension" in text, text[-2000:]
    assert sent and os.waitstatus_to_exitcode(status) == 0, text[-2000:]
    assert "teleop ended" in text


@pytest.mark.integration
def test_cli_headless_script(tmp_path):
    f = tmp_path / "s.json"
    f.write_text(json.dumps([{"t0_s": 0, "t1_s": 0.6, "velocity_mm_s": [1, 0, 0]},
                             {"t0_s": 1.6, "t1_s": 1.7, "velocity_mm_s": [0, 0, 0]}]))
    r = subprocess.run([sys.executable, "-m", "tacter_ctrl.cli.main", "teleop", "--input",
                        f"script:{f}"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, TACTER_CODEGEN="0"),
                       cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "teleop ended" in r.stdout, r.stdout
    assert "move" in r.stdout and "HOLD" in r.stdout, r.stdout   # moved, then held
