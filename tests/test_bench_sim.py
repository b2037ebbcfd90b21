import json

from beliefbot.behaviors.wander import WanderParams
from beliefbot.sim.robot import DEFAULT_STEP_S
from beliefbot.tools.cli import main


def test_bench_sim_wanders_the_tutorial_on_gentle_and_realistic_rings(capsys):
    assert main(["bench", "sim", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    steps = figures["simrobot_steps"]
    # avoid-and-wander cruises at 0.3 m/s at most: one step moves no further than that for
    # DEFAULT_STEP_S; turning in place near walls, it covers most of it, and never stalls
    most = WanderParams().cruise_mps * DEFAULT_STEP_S * steps
    assert 0.5 * most < figures["simrobot_travelled_m"] <= most + 1e-9
    assert 0.5 * most < figures["simrobot_gentle_travelled_m"] <= most + 1e-9
    # on the gentle ring it never stalls; the realistic ring's dropouts and weak echoes may
    # let it touch a wall now and then, which the benchmark reports
    assert figures["simrobot_gentle_stalled_steps"] == 0
    assert 0 <= figures["simrobot_stalled_steps"] < 0.05 * steps
    assert figures["simrobot_smooth_realtime_x"] > 0 and figures["simrobot_gentle_realtime_x"] > 0
    assert figures["pioneersim_sim_s"] > 100.0
    assert figures["large_map_walls"] > 40_000 and figures["large_map_bodies"] > 1
