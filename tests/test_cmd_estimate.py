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
    assert "6. readings: " in out
    assert out.rstrip().splitlines()[-1].startswith(f"Most likely: {verdict} (")


def test_pneumonia_by_default_starts_free_and_runs_both_sequences(capsys):
    assert main(["estimate", "pneumonia"]) == 0
    out = capsys.readouterr().out
    first, second = out.split("-" * 72)
    assert "look like an infection" in first and "probably not an infection" in second
    assert out.count("8 possible observations") == 1  # the model is printed once, before both
    for part in (first, second):
        assert "Belief before anything happens:\n  free       1.0000" in part
        # day 1 from certainty in free: the free row of the transition table
        assert "Belief after the transition:\n  free       0.8000  ################\n  colonized  0.1700" in part


def test_pneumonia_start_state(capsys):
    assert main(["estimate", "pneumonia", "--sequence", "spurious", "--start", "pneumonia"]) == 0
    out = capsys.readouterr().out
    # from pneumonia a day passes: the pneumonia row, 0.00 / 0.10 / 0.90
    assert "Belief after the transition:\n  free       0.0000\n  colonized  0.1000  ##\n  pneumonia  0.9000" in out


def test_unknown_sequence_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exit:
        main(["estimate", "pneumonia", "--sequence", "flu"])
    assert exit.value.code == 2
    assert "invalid choice: 'flu'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit:
        main(["estimate", "pneumonia", "--start", "cured"])
    assert exit.value.code == 2
