import json

from beliefbot.behaviors.wander import WanderParams
from beliefbot.sim.robot import DEFAULT_STEP_S
from beliefbot.tools.cli import main


def test_bench_sim_wanders_the_tutorial_without_stalling(capsys):
    assert main(["bench", "sim", "--json"]) == 0
    figures = json.loads(capsys.readouterr().out)
    steps = figures["simrobot_steps"]
    # avoid-and-wander cruises at 0.3 m/s at most: one step moves no further than that for
    # DEFAULT_STEP_S; turning in place near walls, it covers most of it, and never stalls
    most = WanderParams().cruise_mps * DEFAULT_STEP_S * steps
    assert 0.5 * most < figures["simrobot_travelled_m"] <= most + 1e-9
    assert figures["simrobot_stalled_steps"] == 0
    assert figures["pioneersim_sim_s"] > 100.0
    assert figures["large_map_walls"] > 40_000 and figures["large_map_bodies"] > 1
