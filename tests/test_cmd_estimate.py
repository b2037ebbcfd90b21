import pytest

from beliefbot.tools.cli import main


def test_copier(capsys):
    assert main(["estimate", "copier"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("The copy machine: is it good or bad?\n")
    positions = [out.index(f"  good  {p}") for p in ("0.9863", "0.6918", "0.2428", "0.2457", "0.7226", "0.5336")]
    assert positions == sorted(positions)


@pytest.mark.parametrize("sequence, verdict", [("infection", "pneumonia"), ("spurious", "free")])
def test_pneumonia(sequence, verdict, capsys):
    assert main(["estimate", "pneumonia", "--sequence", sequence]) == 0
    out = capsys.readouterr().out
    assert "3. readings: " in out
    assert out.rstrip().splitlines()[-1].startswith(f"Most likely: {verdict} (")


def test_pneumonia_defaults_to_the_infection(capsys):
    assert main(["estimate", "pneumonia"]) == 0
    assert "look like an infection" in capsys.readouterr().out


def test_unknown_sequence_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["estimate", "pneumonia", "--sequence", "flu"])
    assert exit.value.code == 2
    assert "invalid choice: 'flu'" in capsys.readouterr().err
