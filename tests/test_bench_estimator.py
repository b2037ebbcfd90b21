import json

from beliefbot.tools.cli import main


def test_bench_estimator_agrees_with_its_loop_baseline(capsys):
    assert main(["bench", "estimator", "--json", "--repeat", "100"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["states"] == 400
    assert figures["max_abs_diff_vs_loop"] < 1e-12
    assert {"build_s", "update_us", "loop_update_us", "speedup_vs_loop"} <= figures.keys()
