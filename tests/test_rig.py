"""The rig file: defaults, the shipped rigs, and one clear line for every kind of bad file."""


import pytest
from conftest import one_line_exit_2, run_cli

from hgtool.errors import BadInput
from hgtool.rig import Rig, load_rig
from hgtool.rig_file import RIGS


def test_the_simulated_example_is_the_builtin_default():
    assert load_rig(RIGS / "sim.toml") == Rig()


@pytest.mark.parametrize("name", ["sim.toml", "pioneer-sidewinder.toml", "ssc32.toml", "so101.toml",
                                  "hard-scene.toml", "so101-hard.toml"])
def test_shipped_rigs_load(name):
    rig = load_rig(RIGS / name)
    assert rig.name


def test_a_shipped_rig_is_named_without_its_path(tmp_path, monkeypatch):
    so101 = load_rig(RIGS / "so101.toml")
    assert load_rig("so101") == load_rig("so101.toml") == so101
    assert load_rig(None, task="grasp") == so101  # the arm that can pick, by default
    assert load_rig(None) == load_rig(None, task="center") == Rig()
    mine = tmp_path / "mine.toml"
    mine.write_text('extends = "so101"\nname = "mine"\n')  # a shipped rig under my own
    assert load_rig(mine).arm == so101.arm and load_rig(mine).name == "mine"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "so101.toml").write_text('name = "a file of that name here"\n')
    assert load_rig("so101.toml").name == "a file of that name here"  # a file comes first
    with pytest.raises(BadInput, match=r"^so102: cannot read the rig file: .*shipped rig: .*so101"):
        load_rig("so102")


def test_a_rig_file_builds_on_another_with_extends(tmp_path):
    hard = load_rig(RIGS / "so101-hard.toml")
    so101 = load_rig(RIGS / "so101.toml")
    assert hard.arm == so101.arm and hard.trials == so101.trials  # what it does not say
    assert hard.sim.table_z_m == so101.sim.table_z_m  # a table merges key by key
    assert len(hard.sim.distractors) == 3 and hard.name != so101.name
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(BadInput, match="extends: more than 4 rig files deep"):
        load_rig(tmp_path / "a.toml")
    (tmp_path / "c.toml").write_text("extends = 3\n")
    with pytest.raises(BadInput, match=r"c\.toml: extends: expected the path of another rig file"):
        load_rig(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('extends = "missing.toml"\n')
    with pytest.raises(BadInput, match=r"missing\.toml: cannot read the rig file"):
        load_rig(tmp_path / "d.toml")


def test_resolved_config_round_trips_through_toml(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(Rig().to_toml())
    assert load_rig(path) == Rig()


@pytest.mark.parametrize(("text", "expected"), [
    ("[guidance]\nsigmaa = 0.5\n",
     "guidance.sigmaa: unknown key (expected one of: axis_signs, coefficient_rule, far,"),
    ("[guidance]\nsigma = 'half'\n", "guidance.sigma: expected a valid number, got 'half'"),
    ("[guidance]\nsigma = 1.5\n", "guidance.sigma: expected less than 1, got 1.5"),
    ("[camera]\nwidth = 320.5\n", "camera.width: expected a valid integer, got 320.5"),
    ("[mapping]\nmode = 'cartesian'\n", "mapping.mode: expected 'planar' or 'joint', got 'cartesian'"),
    ("[guidance.near]\nk_pc = 1.0\nk_nc = 0.5\n",
     "guidance.near.k_nc: expected less than or equal to 0, got 0.5"),
    ("[[trials.places]]\nx_m = 0.3\n", "trials.places[0].y_m: required key is missing"),
    ("[vision]\nhsv_low = [1, 2]\n", "vision.hsv_low: List should have at least 3 items"),
    ("[arm]\nhome_deg = [0, 0, 0, 0, 120]\n", "arm: home_deg[4] expected within j5's limits"),
    ("colour = 'red'\n", "colour: unknown key (expected one of: arm, baseline, camera,"),
    ("[camera\nwidth = 3\n", "TOML syntax error: "),
])
def test_bad_files_get_one_line_naming_file_and_key(tmp_path, text, expected):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(BadInput) as info:
        load_rig(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert expected in message
    assert "\n" not in message


def test_missing_file():
    with pytest.raises(BadInput, match=r"nope\.toml: cannot read the rig file: No such file"):
        load_rig("nope.toml")


def test_cli_exits_2_with_one_line_and_no_traceback(tmp_path, capsys):
    path = tmp_path / "rig.toml"
    path.write_text("[guidance]\nsigma = 2\n")
    err = one_line_exit_2(["record", "--sim", "--config", str(path),
                           "--out", str(tmp_path / "r.mcap")], capsys)
    assert err.strip() == f"hgtool: error: {path}: guidance.sigma: expected less than 1, got 2"
    assert "Traceback" not in err
    assert not (tmp_path / "r.mcap").exists()


def test_a_missing_device_is_one_line_and_exit_1(tmp_path, capsys):
    code, _, err = run_cli(["record", "--config", str(RIGS / "pioneer-sidewinder.toml"),
                            "--out", str(tmp_path / "r.mcap")], capsys)
    assert code == 1
    assert err.strip() == "hgtool: error: arm: cannot open /dev/ttyUSB0: No such file or directory"
    assert not (tmp_path / "r.mcap").exists()


def test_devices_on_a_machine_without_any(capsys, monkeypatch):
    import json

    from hgtool.drivers import discover

    monkeypatch.setattr(discover, "serial_ports", lambda: [])
    monkeypatch.setattr(discover, "cameras", lambda: [])
    monkeypatch.setattr(discover, "input_devices", lambda: [])
    code, out, err = run_cli(["devices", "--json"], capsys)
    assert code == 0
    assert json.loads(out) == {"cameras": [], "input_devices": [], "serial_ports": []}
    assert "cameras: none found" in err and "serial ports: none found" in err
