import json

from beliefbot.tools.cli import main


def test_bench_p2os_finds_what_the_bytewise_baseline_finds(capsys):
    assert main(["bench", "p2os", "--json", "--repeat", "200"]) == 0
    figures = json.loads(capsys.readouterr().out)
    assert figures["sips"] == 200 and figures["same_packets_as_bytewise"] is True
    assert {"reader_mb_per_s", "bytewise_mb_per_s", "reader_vs_bytewise_x", "decode_us_per_sip",
            "line_headroom_x", "sip_rate_headroom_x"} <= figures.keys()
