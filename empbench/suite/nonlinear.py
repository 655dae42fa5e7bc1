"""Nonlinear tasks, scored against the certified reference (the declared discrete alphabet, Blahut-Arimoto).

* Pendulum at k = 5, 10, 20: the shipped pendulum (``envs_xml/pendulum.xml``) with a longer horizon and an 11 x 11
  grid. Linearisation holds at k = 5 and breaks as the horizon grows (the pole swings through the nonlinearity);
  at k = 10 and 20 the alphabet holds each action for 2 and 4 steps (2**5 sequences, see
  ``empbench_reference.alphabets``).
* Boxes with a wall gap: a ball of radius 1 in a 12 x 12 box (top-down, velocity servos moving it at most 0.5 per
  step, as in the double tunnel) with a wall 3 thick across the middle and one gap of a given width in it. The gap
  is the tunnel of the double tunnel as a dose: the narrower it is, the fewer futures a ball inside it has.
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
