"""Nonlinear tasks, scored against the certified reference (the declared discrete alphabet, Blahut-Arimoto).

* Pendulum at k = 5, 10, 20: the shipped pendulum (``envs_xml/pendulum.xml``) with a longer horizon and an 11 x 11
  grid. Linearisation holds at k = 5 and breaks as the horizon grows (the pole swings through the nonlinearity);
  at k = 10 and 20 the alphabet holds each action for 2 and 4 steps (2**5 sequences, see
  ``empbench.maths.alphabets``).
* Boxes with a wall gap: a ball of radius 1 in a 12 x 12 box (top-down, velocity servos moving it at most 0.5 per
  step, as in the double tunnel) with a wall 3 thick across the middle and one gap of a given width in it. The gap
  is the tunnel of the double tunnel as a dose: the narrower it is, the fewer futures a ball inside it has.
* An acrobot (two links, the elbow actuated, the shoulder passive), k = 5 and 10: underactuated and chaotic, a
  4-dimensional state, the reference on a small grid of both angles at rest.
* Contact: a box with dry friction pushed along a rail against a wall (stick-slip and a hard contact), with and
  without friction.
"""

from __future__ import annotations

import re

from empbench.suite.params import ParamError, check_range, check_whole


def pendulum_mjcf(pendulum_xml: str, *, horizon: int, levels: int, hold: int, grid: int = 11) -> str:
    """The shipped pendulum's MJCF with horizon ``horizon``, a ``grid`` x ``grid`` landscape, a declared
    alphabet and the alphabet truth."""
    check_whole("suite/pendulum", "horizon", horizon, 1, 40)
    check_whole("suite/pendulum", "levels", levels, 2, 5)
    check_whole("suite/pendulum", "hold", hold, 1, horizon)
    check_whole("suite/pendulum", "grid", grid, 2, 41)
    if levels ** -(-horizon // hold) > 4096:
        raise ParamError(f"task 'suite/pendulum-k{horizon}': parameter 'hold' = {hold} leaves "
                         f"{levels ** -(-horizon // hold)} reference sequences (> 4096); raise 'hold'")
    xml = re.sub(r'(<numeric name="empbench:horizon" data=")[^"]*(")', rf"\g<1>{horizon}\g<2>", pendulum_xml)
    xml = re.sub(r'(<numeric name="empbench:grid_shape" data=")[^"]*(")', rf"\g<1>{grid} {grid}\g<2>", xml)
    # the power stays the mean power of uniform actions, P = k*nu/3
    xml = re.sub(r'(<numeric name="empbench:power" data=")[^"]*(")', rf"\g<1>{horizon / 3!r}\g<2>", xml)
    extra = (f'<numeric name="empbench:alphabet_levels" data="{levels}"/>'
             f'<numeric name="empbench:alphabet_hold" data="{hold}"/>'
             '<text name="empbench:truth" data="alphabet"/>')
    return xml.replace("</custom>", extra + "</custom>")


def gap_mjcf(gap: float, *, name: str, grid: int = 9) -> str:
    """A ball in a 12 x 12 box with a wall (y in [-1.5, 1.5]) across it and one gap of width ``gap`` at x = 0."""
    check_range(name, "gap", gap, 2.0, 10.0)  # the ball's diameter is 2: a narrower gap is a closed wall
    check_whole(name, "grid", grid, 2, 41)
    half = gap / 2
    left_w = (6.0 - half) / 2  # half-widths of the two wall pieces
    walls = (f'<geom name="wall_left" class="wall" pos="-6.5 0 0" size="0.5 7 1"/>'
             f'<geom name="wall_right" class="wall" pos="6.5 0 0" size="0.5 7 1"/>'
             f'<geom name="wall_top" class="wall" pos="0 6.5 0" size="7 0.5 1"/>'
             f'<geom name="wall_bottom" class="wall" pos="0 -6.5 0" size="7 0.5 1"/>'
             f'<geom name="divider_left" class="wall" pos="{-(half + left_w)!r} 0 0" size="{left_w!r} 1.5 1"/>'
             f'<geom name="divider_right" class="wall" pos="{half + left_w!r} 0 0" size="{left_w!r} 1.5 1"/>')
    servo = 'ctrllimited="true" ctrlrange="-1 1" gainprm="5000" biastype="affine" biasprm="0 0 -1000"'
    custom = {
        "control_dt": "0.1", "horizon": "5", "action_low": "-1 -1", "action_high": "1 1", "noise_std": "0.05",
        "power": repr(10 / 3), "state_scale": "6 6", "state_wrap": "0 0", "grid_low": "-4.8 -4.8",
        "grid_high": "4.8 4.8", "grid_shape": f"{grid} {grid}", "reset_low": "-4.9 -4.9", "reset_high": "4.9 4.9",
        "start": "-4 4", "episode_steps": "200", "frames": "1", "alphabet_levels": "2", "alphabet_hold": "1",
        "region:gap": f"{-half!r} -1.5 {half!r} 1.5", "region:open": "-4.9 2.6 4.9 4.9",
    }
    fields = "".join(f'<numeric name="empbench:{k}" data="{v}"/>' for k, v in custom.items())
    fields += ('<text name="empbench:state" data="x.pos y.pos"/><text name="empbench:grid_mask" '
               'data="collision-free"/><text name="empbench:camera" data="top"/>'
               '<text name="empbench:truth" data="alphabet"/>')
    return (f'<mujoco model="empbench_{name.replace("/", "_")}"><compiler angle="radian"/>'
            '<option timestep="0.01" gravity="0 0 0" integrator="implicitfast"/>'
            '<visual><quality shadowsize="0" offsamples="0"/><global offwidth="64" offheight="64"/>'
            '<headlight ambient="0.8 0.8 0.8" diffuse="0.2 0.2 0.2" specular="0 0 0"/></visual>'
            '<default><geom condim="1" solimp="0.99 0.999 0.001" solref="-100000 -2000" rgba="0.45 0.45 0.45 1"/>'
            '<default class="wall"><geom type="box" contype="1" conaffinity="1"/></default></default>'
            '<worldbody><camera name="top" mode="fixed" pos="0 0 30" xyaxes="1 0 0 0 1 0" '
            'projection="orthographic" fovy="14"/>'
            '<geom name="floor" type="box" pos="0 0 -2" size="7 7 0.1" rgba="0.95 0.95 0.95 1" contype="0" '
            f'conaffinity="0"/>{walls}'
            '<body name="ball" pos="0 0 0"><joint name="x" type="slide" axis="1 0 0"/>'
            '<joint name="y" type="slide" axis="0 1 0"/><geom name="ball" type="sphere" size="1" mass="1" '
            'rgba="0.1 0.3 0.9 1" contype="1" conaffinity="1"/></body></worldbody>'
            f'<actuator><general name="vx" joint="x" {servo}/><general name="vy" joint="y" {servo}/></actuator>'
            f'<custom>{fields}</custom></mujoco>')


def _channel_fields(custom: dict[str, str], texts: dict[str, str]) -> str:
    fields = "".join(f'<numeric name="empbench:{k}" data="{v}"/>' for k, v in custom.items())
    return fields + "".join(f'<text name="empbench:{k}" data="{v}"/>' for k, v in texts.items())


_VISUAL = ('<visual><quality shadowsize="0" offsamples="0"/><global offwidth="64" offheight="64"/>'
           '<headlight ambient="0.8 0.8 0.8" diffuse="0.2 0.2 0.2" specular="0 0 0"/></visual>')


def acrobot_mjcf(*, name: str, horizon: int, levels: int, hold: int, grid: int = 7) -> str:
    """An acrobot: two links of length 1 and mass 1 (point masses at the link ends), hinges along y, theta = 0
    upright for both (the elbow angle relative to the upper link), g = 9.81, light damping 0.05; one motor of gear
    2 at the elbow only (the shoulder is passive). State (shoulder, elbow, their velocities), angles wrapped and
    scaled by pi, velocities by 10; the grid is ``grid`` x ``grid`` over both angles at rest."""
    check_whole(name, "horizon", horizon, 1, 20)
    check_whole(name, "levels", levels, 2, 5)
    check_whole(name, "hold", hold, 1, horizon)
    check_whole(name, "grid", grid, 2, 15)
    if levels ** -(-horizon // hold) > 4096:
        raise ParamError(f"task {name!r}: parameter 'hold' = {hold} leaves {levels ** -(-horizon // hold)} "
                         "reference sequences (> 4096); raise 'hold'")
    pi = repr(3.141592653589793)
    custom = {
        "control_dt": "0.1", "horizon": str(horizon), "action_low": "-1", "action_high": "1", "noise_std": "0.05",
        "power": repr(horizon / 3), "state_scale": f"{pi} {pi} 10 10", "state_wrap": "1 1 0 0",
        "grid_low": f"-{pi} -{pi} 0 0", "grid_high": f"{pi} {pi} 0 0", "grid_shape": f"{grid} {grid} 1 1",
        "reset_low": f"-{pi} -{pi} -3 -3", "reset_high": f"{pi} {pi} 3 3", "start": f"{pi} 0 0 0",
        "episode_steps": "200", "frames": "2", "alphabet_levels": str(levels), "alphabet_hold": str(hold),
    }
    texts = {"state": "shoulder.pos elbow.pos shoulder.vel elbow.vel", "grid_mask": "none", "camera": "side",
             "truth": "alphabet"}
    return (f'<mujoco model="empbench_{name.replace("/", "_")}"><compiler angle="radian"/>'
            '<option timestep="0.01" gravity="0 0 -9.81" integrator="Euler"/>'
            f'{_VISUAL}<default><geom contype="0" conaffinity="0"/></default><worldbody>'
            '<camera name="side" mode="fixed" pos="0 -4 0" xyaxes="1 0 0 0 0 1" projection="orthographic" '
            'fovy="4.6"/>'
            '<body name="upper"><joint name="shoulder" type="hinge" axis="0 -1 0" damping="0.05"/>'
            '<inertial pos="0 0 1" mass="1" diaginertia="1e-6 1e-6 1e-6"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 1" size="0.08" rgba="0.12 0.12 0.15 1" mass="0"/>'
            '<body name="lower" pos="0 0 1"><joint name="elbow" type="hinge" axis="0 -1 0" damping="0.05"/>'
            '<inertial pos="0 0 1" mass="1" diaginertia="1e-6 1e-6 1e-6"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 1" size="0.08" rgba="0.85 0.1 0.1 1" mass="0"/>'
            '</body></body></worldbody>'
            '<actuator><motor name="elbow_torque" joint="elbow" gear="2" ctrllimited="true" ctrlrange="-1 1"/>'
            f'</actuator><custom>{_channel_fields(custom, texts)}</custom></mujoco>')


def contact_mjcf(*, name: str, friction: float, horizon: int = 5, levels: int = 3, grid: int = 9) -> str:
    """A box of mass 1 (half-width 0.2) on a slide joint along x with dry (Coulomb) friction ``friction`` N
    (MuJoCo's joint ``frictionloss``: it sticks until a force exceeds it), pushed by one motor of gear 4 (at most
    4 N), against a rigid wall whose face is at x = 1 (the box touches it at x = 0.8). State (x, x_dot) scaled by
    (1, 2); the grid spans x in [-1, 0.8] and x_dot in [-2, 2], collision-free."""
    check_range(name, "friction", friction, 0.0, 3.5, low_open=False)  # the motor (4 N) must overcome it
    check_whole(name, "horizon", horizon, 1, 10)
    check_whole(name, "levels", levels, 2, 5)
    check_whole(name, "grid", grid, 2, 21)
    if levels ** horizon > 4096:
        raise ParamError(f"task {name!r}: parameter 'levels' = {levels} leaves {levels ** horizon} reference "
                         "sequences (> 4096); lower 'levels' or 'horizon'")
    custom = {
        "control_dt": "0.1", "horizon": str(horizon), "action_low": "-1", "action_high": "1", "noise_std": "0.05",
        "power": repr(horizon / 3), "state_scale": "1 2", "state_wrap": "0 0", "grid_low": "-1 -2",
        "grid_high": "0.8 2", "grid_shape": f"{grid} {grid}", "reset_low": "-1 -2", "reset_high": "0.8 2",
        "start": "0 0", "episode_steps": "200", "frames": "1", "alphabet_levels": str(levels),
        "alphabet_hold": "1", "region:at_wall": "0.6 -2 0.8 2",
    }
    texts = {"state": "x.pos x.vel", "grid_mask": "collision-free", "camera": "side", "truth": "alphabet"}
    return (f'<mujoco model="empbench_{name.replace("/", "_")}"><compiler angle="radian"/>'
            '<option timestep="0.005" gravity="0 0 -9.81" integrator="implicitfast"/>'
            f'{_VISUAL}<default><geom condim="1" solimp="0.99 0.999 0.001" solref="-100000 -2000" '
            'contype="1" conaffinity="1"/></default><worldbody>'
            '<camera name="side" mode="fixed" pos="0 -4 0.2" xyaxes="1 0 0 0 0 1" projection="orthographic" '
            'fovy="3"/>'
            '<geom name="wall" type="box" pos="1.1 0 0.2" size="0.1 0.5 0.4" rgba="0.45 0.45 0.45 1"/>'
            '<geom name="floor" type="box" pos="0 0 -0.25" size="1.4 0.5 0.05" rgba="0.9 0.9 0.9 1" contype="0" '
            'conaffinity="0"/>'
            f'<body name="box"><joint name="x" type="slide" axis="1 0 0" frictionloss="{friction!r}"/>'
            '<geom name="box" type="box" size="0.2 0.2 0.2" mass="1" rgba="0.1 0.3 0.9 1"/></body></worldbody>'
            '<actuator><motor name="push" joint="x" gear="4" ctrllimited="true" ctrlrange="-1 1"/></actuator>'
            f'<custom>{_channel_fields(custom, texts)}</custom></mujoco>')
