import json
from pathlib import Path

import pytest

from beliefbot.behaviors.runs import RunConfig
from beliefbot.behaviors.sweep_file import SweepError, check_sweep, load_sweep, run_config
from beliefbot.localization import GaussianSensor
from beliefbot.robot import open_robot
from beliefbot.tools.cli import main
from sweep_helpers import sweep_of


def test_a_sweep_file_crosses_its_fields_in_order_with_labels(tmp_path):
    sweep = sweep_of("""
label = "{world} at {grid}"
seeds = [3, 5]
[base]
steps = 40
[cross]
world = ["tutorial", "shannon"]
grid = [10, [12, 14, 16]]
""", tmp_path)
    assert [c.label for c in sweep.conditions] == ["tutorial at 10", "tutorial at [12, 14, 16]",
                                                   "shannon at 10", "shannon at [12, 14, 16]"]
    assert sweep.conditions[0].fields == {"steps": 40, "world": "tutorial", "grid": [10, 10, 10]}
    assert sweep.conditions[3].fields["grid"] == [12, 14, 16]
    jobs = sweep.jobs()
    assert [(j.condition_index, j.seed) for j in jobs] == [(c, s) for c in range(4) for s in (3, 5)]
    assert len({j.run_id for j in jobs}) == 8
    assert sweep.name == "s"


def test_written_conditions_cross_with_cross_and_take_base_fields(tmp_path):
    sweep = sweep_of("""
seeds = 1
[base]
steps = 30
grid = 10
[cross]
update_every = [1, 5]
[[conditions]]
label = "wander"
[[conditions]]
label = "stay"
behavior = "stay"
grid = 6
""", tmp_path)
    labels = [c.label for c in sweep.conditions]
    assert labels == ["wander update_every 1", "wander update_every 5", "stay update_every 1", "stay update_every 5"]
    assert sweep.conditions[2].fields == {"steps": 30, "grid": [6, 6, 6], "behavior": "stay", "update_every": 1}


def test_fields_become_a_run_config_and_a_sim_url(tmp_path):
    fields = {"world": "shannon", "grid": [10, 12, 14], "sonar": {"sigma_m": 0.03, "rays": 7},
              "sim": {"noise": "off"}, "sensor": {"model": "gauss", "sigma_m": 0.25}, "kidnap_at": False,
              "update_every": 3, "steps": 50, "start": "map", "behavior": "stay"}
    config = run_config(fields, 7, tmp_path)
    assert config == RunConfig(robot="sim:shannon?sonar_sigma_m=0.03&sonar_rays=7&noise=off", grid=(10, 12, 14),
                               update_every=3, steps=50, seed=7, sensor=GaussianSensor(sigma_m=0.25),
                               kidnap_at=None, start="map", behavior="stay", video=False, progress=False)
    # the knobs reach the simulator
    with open_robot(config.robot) as robot:
        assert robot.sim.sonar_model.rays == 7
    preset = run_config({"sonar": "realistic", "robot_type": "p3dx"}, 0, tmp_path)
    if "robot_type" in RunConfig.__dataclass_fields__:
        assert preset.robot == "sim:tutorial?sonar=realistic" and preset.robot_type == "p3dx"
    else:  # this version's runs take the robot type from the simulated robot's URL
        assert preset.robot == "sim:tutorial?sonar=realistic&robot=p3dx"


def test_relative_map_and_model_files_are_read_beside_the_sweep_file(tmp_path):
    (tmp_path / "model.json").write_text(json.dumps({"model": "gauss", "sigma_m": 0.3}))
    world = Path(__file__).parent.parent / "maps" / "worlds" / "shannon.toml"
    (tmp_path / "room.toml").write_text(world.read_text())
    config = run_config({"world": "room.toml", "sensor": "model.json"}, 0, tmp_path)
    assert config.robot == f"sim:{tmp_path / 'room.toml'}"
    assert config.sensor == GaussianSensor(sigma_m=0.3)


def test_named_sensor_models_win_over_a_folder_of_that_name_beside_the_sweep(tmp_path):
    from beliefbot.localization.sensor import LAB_SENSOR, sensor_model_from_spec
    (tmp_path / "lab").mkdir()  # docs/ holds a lab/ folder of pictures beside the example sweep
    assert run_config({"sensor": "lab"}, 0, tmp_path).sensor == LAB_SENSOR
    assert run_config({"sensor": "calibrated"}, 0, tmp_path).sensor == sensor_model_from_spec("calibrated")


@pytest.mark.parametrize("text, message", [
    ("seed = 3", r"s.toml: unknown key 'seed'; expected some of name"),
    ("[base]\ngrdi = 20", r"s.toml: \[base\]: unknown key 'grdi'; expected some of .*grid"),
    ("[base]\nrobot = 'sim:tutorial'", r"\[base\]: key 'robot' is not a sweep field: name the world"),
    ("[cross]\ngrid = 20", r"\[cross\] key 'grid': expected a non-empty list"),
    ("[cross]\ngrid = [20, 'x']", r"\[cross\]: key 'grid': expected K .* got 'x'"),
    ("[[conditions]]\nsteps = -1", r"\[\[conditions\]\] 1: key 'steps': expected a positive integer, got -1"),
    ("[[conditions]]\nlabel = 'a'\n[[conditions]]\nlabel = 'a'", r"conditions 1 and 2 are both labelled 'a'"),
    ("seeds = 0", r"key 'seeds': expected a count N >= 1"),
    ("label = '{wrold}'\n[cross]\nworld = ['empty']", r"key 'label': '\{wrold\}' names 'wrold'"),
    ("[base]\nkidnap_at = 'never'", r"key 'kidnap_at': expected a step >= 1, \"auto\" or false"),
    ("[base\n", r"s.toml: not TOML"),
    ("[base]\nlog = 'a.jsonl'\nsteps = 3", r"\[\[conditions\]\] 1: key 'steps' does not go with 'log'"),
])
def test_a_malformed_sweep_file_names_the_bad_key(tmp_path, text, message):
    with pytest.raises(SweepError, match=message):
        sweep_of(text, tmp_path)


@pytest.mark.parametrize("text, message", [
    ("[base]\nworld = 'nowhere'", r"condition 's': .*nowhere"),
    ("[base]\nsonar = { sigma_m = 0.03, beams = 3 }", r"condition 's': .*unknown parameter 'sonar_beams'"),
    ("[base]\nsensor = 'missing.json'", r"condition 's': .*missing.json"),
    ("[base]\nsteps = 10\nkidnap_at = 20", r"condition 's': .*kidnap-at 20: expected a step in 1..10"),
    ("seeds = [0, 1]\n[base]\nlog = 'runs/s{seed}/log.jsonl'", r"condition 's': key 'log': .*runs/s0/log.jsonl: no "
                                                              r"such run log"),
    ("[base]\nlog = 'runs/{world}/log.jsonl'", r"condition 's': key 'log': .*only \{seed\} may be named"),
])
def test_a_sweep_is_checked_as_its_runs_would_be_before_any_runs(tmp_path, text, message):
    with pytest.raises(SweepError, match=message):
        check_sweep(sweep_of(text, tmp_path))


def test_the_command_refuses_a_bad_key_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[cross]\ngrids = [10, 20]\n")
    assert main(["sweep", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown key 'grids'" in err and "bad.toml" in err


def test_the_readme_s_example_sweep_file_is_a_valid_sweep():
    sweep = load_sweep(Path(__file__).parent.parent / "docs" / "sweep-rings.toml")
    check_sweep(sweep)
    rings = ("gentle ring, lab model", "realistic ring, lab model", "realistic ring, calibrated")
    assert [c.label for c in sweep.conditions] == [f"{ring}, grid {k}" for ring in rings for k in (10, 20, 30)]
    assert len(sweep.jobs()) == 9 * 8
