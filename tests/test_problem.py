"""Problem files: what loads, and the one-line errors for what does not."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.errors import InputError
from pipeline.model.problem import load_problem, problem_to_mapping
from pipeline.model.study import problem_study

runner = CliRunner()

GOOD = {
    "name": "two",
    "workspace": {"xmin": 0, "xmax": 40, "ymin": 0, "ymax": 40},
    "robot": {"radius": 2, "start": [4, 36]},
    "parts": [
        {"radius": 2.0, "start": [10, 10], "goal": [20, 20]},
        {"radius": 3.0, "start": [30, 10], "goal": [27, 20]},
    ],
    "params": {"k3": 24, "switch_budget": 40},
}


def write(tmp_path, data, name="p.yaml"):
    path = tmp_path / name
    text = json.dumps(data) if name.endswith(".json") else yaml.safe_dump(data)
    path.write_text(text)
    return path


def test_round_trip(tmp_path):
    prob, params = load_problem(write(tmp_path, GOOD))
    assert prob.n_parts == 2 and params == {"k3": 24, "switch_budget": 40}
    again, _ = load_problem(write(tmp_path, problem_to_mapping(prob, params), "q.json"))
    np.testing.assert_array_equal(again.goals, prob.goals)


def test_a_problem_maps_to_plain_python_floats_equal_to_its_arrays():
    """study.json and the fingerprint hold these values: numpy scalars would not serialise alike."""
    from pipeline.model.study import load_study

    for spec in load_study("paper").runs[:30]:
        p = spec.problem
        m = problem_to_mapping(p)
        flat = [*m["workspace"].values(), m["robot"]["radius"], *m["robot"]["start"],
                *(v for part in m["parts"] for v in (part["radius"], *part["start"], *part["goal"]))]
        assert all(type(v) is float for v in flat)
        assert flat == [*map(float, p.box), p.robot_radius, *map(float, p.robot_start),
                        *(v for i in range(p.n_parts) for v in (float(p.radii[i]), *map(float, p.starts[i]),
                                                               *map(float, p.goals[i])))]
        assert yaml.safe_load(yaml.safe_dump(m)) == m


def test_cli_runs_a_problem_file(tmp_path, warm):
    path = write(tmp_path, GOOD)
    r = runner.invoke(app, ["simulate", "--problem", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "out" / "runs.parquet").exists()
    assert "two" in r.stdout


def mutate(path: str, value):
    data = json.loads(json.dumps(GOOD))
    *keys, last = path.split(".")
    node = data
    for k in keys:
        node = node[int(k)] if k.isdigit() else node[k]
    if value is KeyError:
        del node[int(last) if last.isdigit() else last]
    else:
        node[int(last) if last.isdigit() else last] = value
    return data


BAD = [
    ("parts.1.start", [11, 10], "parts[1].start: overlaps parts[0].start"),
    ("parts.1.goal", [21, 21], "parts[1].goal: overlaps parts[0].goal"),
    ("parts.0.start", [1, 10], "parts[0].start"),  # outside the workspace
    ("parts.0.radius", -1, "parts[0].radius: must be a positive"),
    ("parts.0.radius", 0, "parts[0].radius: must be a positive"),
    ("parts.0.goal", [float("nan"), 3], "parts[0].goal[0]: must be finite"),
    ("parts.0.start", "here", "parts[0].start: expected [x, y]"),
    ("parts.0.radius", "big", "parts[0].radius: expected a number"),
    ("parts.0.raduis", 2, "parts[0].raduis: unknown key"),
    ("robot.start", [10, 10], "robot.start: overlaps parts[0].start"),
    ("robot.speed", 1, "robot.speed: unknown key"),
    ("workspace.xmax", -5, "workspace"),
    ("parts", [], "parts: need at least one part"),
    ("params.k4", 3, "params.k4: unknown parameter"),
    ("params.k3", -2, "params.k3: must be a positive"),
    ("params.variant", "fancy", "params.variant: must be one of"),
    ("workspace", KeyError, "problem.workspace: missing"),
]


@pytest.mark.parametrize(("field", "value", "message"), BAD, ids=[b[2].split(":")[0] + "-" + str(i) for i, b in enumerate(BAD)])
def test_bad_problem_is_one_line_exit_2(tmp_path, field, value, message):
    path = write(tmp_path, mutate(field, value), "p.json")
    r = runner.invoke(app, ["simulate", "--problem", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 2, r.output
    assert message in r.stderr
    assert "Traceback" not in r.output
    assert len(r.stderr.strip().splitlines()) == 1
    with pytest.raises(InputError):
        problem_study(path)
    assert not (tmp_path / "out").exists()  # nothing written for bad input


@pytest.mark.parametrize("content", ["workspace: [0, 1", "{]", ""])
def test_unparseable_file(tmp_path, content):
    path = tmp_path / "p.yaml"
    path.write_text(content)
    r = runner.invoke(app, ["simulate", "--problem", str(path)])
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert str(path) in r.stderr or "problem" in r.stderr
    if not content:
        assert "empty; expected a mapping" in r.stderr


def test_missing_file_and_bad_options(tmp_path):
    r = runner.invoke(app, ["simulate", "--problem", str(tmp_path / "nope.yaml")])
    assert r.exit_code == 2 and "no such file" in r.stderr
    r = runner.invoke(app, ["simulate", "--study", "nosuch"])
    assert r.exit_code == 2 and "not a built-in study" in r.stderr
    r = runner.invoke(app, ["simulate", "--set", "k3", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "KEY=VALUE" in r.stderr
    r = runner.invoke(app, ["simulate", "--set", "k9=3", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "unknown parameter" in r.stderr
    r = runner.invoke(app, ["simulate", "--set", "k3=abc", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "expected a float" in r.stderr
    r = runner.invoke(app, ["simulate", "--study", "smoke", "--goal", "z", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "not a goal" in r.stderr


@pytest.mark.parametrize("name", ["../../escaped", "a/b", ".hidden", "..", 42, ""])
def test_a_name_that_is_not_a_plain_file_name_is_refused(name, tmp_path):
    """Names become file names under --out: none may point outside it or hide among temporary files."""
    from pipeline.model.problem import check_name
    from pipeline.model.sweep import load_sweep

    with pytest.raises(InputError, match=r"^name: expected a non-empty string without '/'"):
        check_name(name)
    f = tmp_path / "s.yaml"
    f.write_text(f"study: smoke\nname: {name!r}\ngrid:\n  k3: [16]\n")
    with pytest.raises(InputError, match=r"^s.yaml: name: expected"):
        load_sweep(f)


def test_a_count_too_large_for_the_kernels_is_an_input_error(tmp_path):
    r = CliRunner().invoke(app, ["simulate", "--study", "smoke", "--run", "a-00", "--out", str(tmp_path / "s"),
                                 "--set", "max_steps=99999999999999999999"])
    assert r.exit_code == 2 and r.stderr.startswith("error: params.max_steps: must be at most"), r.output
    assert not (tmp_path / "s").exists()
    r = CliRunner().invoke(app, ["simulate", "--study", "smoke", "--set", "max_steps=x"])
    assert r.exit_code == 2 and "expected an int," in r.stderr


def test_a_tolerance_as_large_as_a_disk_is_an_input_error():
    """goal_tol=1e300 counted every part placed at step 0; mate_tol=10 towed from 10 units away."""
    from pipeline.model.study import load_study

    study = load_study("smoke")
    spec = study.runs[0]
    for key in ("goal_tol", "mate_tol"):
        with pytest.raises(InputError, match=rf"params.{key}: must be smaller than every disk's radius, and part0's "
                                             r"is 2.5 in "):
            dataclasses.replace(spec, params=spec.params.replace(**{key: 2.5}))
        dataclasses.replace(spec, params=spec.params.replace(**{key: 2.4}))  # below it: accepted
    small_robot = dataclasses.replace(spec.problem, robot_radius=1.5)
    with pytest.raises(InputError, match=r"params.mate_tol: .*and the robot's is 1.5 in "):
        dataclasses.replace(spec, problem=small_robot, params=spec.params.replace(mate_tol=2.0))


@pytest.mark.parametrize("name", ["p.yaml", "p.json"])
def test_a_key_given_twice_is_refused_not_silently_the_last(tmp_path, name):
    """YAML and JSON parsers keep the last of two equal keys: a file's second `k3` replaced its first unseen."""
    text = json.dumps(GOOD) if name.endswith(".json") else yaml.safe_dump(GOOD)
    text = text.replace('"k3": 24', '"k3": 24, "k3": 48') if name.endswith(".json") else text.replace(
        "  k3: 24\n", "  k3: 24\n  k3: 48\n")
    assert text.count("k3") == 2
    path = tmp_path / name
    path.write_text(text)
    r = runner.invoke(app, ["simulate", "--problem", str(path), "--out", str(tmp_path / "out")])
    assert r.exit_code == 2, r.output
    assert "'k3' is given twice" in r.stderr and str(path) in r.stderr and len(r.stderr.strip().splitlines()) == 1
    if name.endswith(".yaml"):
        assert "lines" in r.stderr  # where the two are
    assert not (tmp_path / "out").exists()


def test_yaml_exponent_floats_without_a_dot_are_numbers(tmp_path):
    """PyYAML (YAML 1.1) reads 1e-9 as the string '1e-9', and the parameter check then refused
    a number; YAML 1.2 and every other tool read a float."""
    from pipeline.io import read_structured

    path = tmp_path / "v.yaml"
    path.write_text("a: 1e-9\nb: 2E3\nc: -1e+2\nd: 1.5e-3\ne: '1e-9'\nf: 1e9x\ng: 12\nh: e5\ni: 2.4e1\nj: .5e1\n")
    got = read_structured(path)
    assert got == {"a": 1e-9, "b": 2000.0, "c": -100.0, "d": 1.5e-3, "e": "1e-9", "f": "1e9x", "g": 12, "h": "e5",
                   "i": 24.0, "j": 5.0}
    assert [type(got[k]) for k in "abcg"] == [float, float, float, int]
    prob_path = tmp_path / "p.yaml"
    prob_path.write_text(yaml.safe_dump(GOOD).replace("  k3: 24\n", "  k3: 2.4e1\n  goal_tol: 1e-2\n"))
    assert load_problem(prob_path)[1] == {"k3": 24.0, "goal_tol": 0.01, "switch_budget": 40}
