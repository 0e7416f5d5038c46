"""Specs: defaults from SPEC, every validation rule, FILE:LINE: key.path messages, --set."""

from __future__ import annotations

import copy
import math
import pickle
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from fishexp.config import ExperimentSpec, dump_spec, load_spec
from fishexp.errors import InputError


def write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def problems(path: Path, overrides: list[str] | None = None) -> list[str]:
    with pytest.raises(InputError) as info:
        load_spec(path, overrides)
    return info.value.problems


def test_defaults_follow_spec() -> None:
    s = load_spec_from({})
    assert s.model.preset == "corrected"
    assert s.model.tail_frequency == pytest.approx(2 * math.pi)
    assert s.model.k_moment.simplified == pytest.approx(0.2034)
    assert s.constraints.alpha_a_deg == (1.2, 30.0)
    assert s.plan.inputs == "alpha"  # corrected -> alpha
    assert s.track.control_horizon == s.track.horizon
    assert s.track.sim_dt == pytest.approx(s.track.sample_time / 20)
    assert s.track.duration == s.plan.horizon


def load_spec_from(data: dict) -> ExperimentSpec:
    from fishexp.config import validate_data

    return validate_data(data)


def test_paper_literal_defaults_to_u_inputs() -> None:
    s = load_spec_from({"model": {"preset": "paper_literal"},
                        "plan": {"initial_state": {"alpha_a_deg": 2.0}}})
    assert s.plan.inputs == "u" and s.track.inputs == "u"


def test_resolved_config_round_trips(experiments: Path, tmp_path: Path) -> None:
    for f in experiments.glob("*.yaml"):
        if f.name.startswith("sweep-"):
            continue
        spec = load_spec(f)
        again = load_spec(write(tmp_path, dump_spec(spec), f"{f.stem}-resolved.yaml"))
        assert again == spec


@pytest.mark.parametrize(
    ("body", "line", "key", "words"),
    [
        ("pdf:\n  kind: gaussian\n  cov: [[0.1, 0.2], [0.2, 0.1]]\n", 3, "pdf.cov", "positive definite"),
        ("pdf:\n  kind: gaussian\n  cov: [[0.1, 0.0], [0.05, 0.1]]\n", 3, "pdf.cov", "symmetric"),
        ("constraints:\n  alpha0_deg: [10, -10]\n", 2, "constraints.alpha0_deg", "low end"),
        ("constraints:\n  u1: [0.5, 0.1]\n", 2, "constraints.u1", "low end"),
        ("plan:\n  horizon: 5\n  dt: 0.3\n", 3, "plan.dt", "does not divide"),
        ("plan:\n  horizon: 1\n  dt: 2\n", 3, "plan.dt", "larger than the horizon"),
        ("track:\n  horizon: 10\n  control_horizon: 12\n", 3, "track.control_horizon", "longer than"),
        ("track:\n  sample_time: 1.0\n  sim_dt: 0.3\n", 3, "track.sim_dt", "does not divide"),
        ("pdf:\n  kind: mixture\n  components:\n    - {weight: -1, mean: [1, 1], cov: [[1, 0], [0, 1]]}\n",
         4, "pdf.components.0.weight", "greater than 0"),
        ("domain:\n  size: [6, 0]\n", 2, "domain.size", "positive"),
        ("pdf:\n  kind: grid\n  file: missing.npy\n", 3, "pdf.file", "does not exist"),
        ("plan:\n  bogus: 3\n", 2, "plan.bogus", "unknown key"),
        ("model:\n  preset: literal\n", 2, "model.preset", "paper_literal"),
        ("plan:\n  initial_state:\n    X: 9\n", 3, "plan.initial_state.X", "outside the domain"),
        ("track:\n  initial_offset: {X: 1.0e6}\n", 2, "track.initial_offset.X",
         "the plant would start at X = 1e+06 m (plan.initial_state.X + this), outside the domain"),
        ("constraints:\n  alpha_a_deg: [0, 30]\n", 2, "constraints.alpha_a_deg", "stationary"),
        ("pdf:\n  kind: cone\n", 2, "pdf.kind", "gaussian, mixture, uniform, grid"),
        ("track:\n  sample_time: 0.7\n", 2, "track.sample_time", "does not divide"),
        ("plan:\n  harmonics: true\n", 2, "plan.harmonics", "valid integer, got true"),
        ("track:\n  Q: [1, 1]\n", 2, "track.Q", "expected a number or a list of 3 numbers"),
        ("track:\n  duration: false\n", 2, "track.duration", "valid number, got false"),
        ("constraints:\n  alpha0_deg: [true, 30]\n", 2, "constraints.alpha0_deg.0", "got true"),
        ("track:\n  mismatch:\n    params: {m_b: true}\n", 3, "track.mismatch.params.m_b", "got true"),
        ("plan:\n  horizon: true\n", 2, "plan.horizon", "got true"),  # (not copied to track.duration)
        ("plan:\n  inputs: x\n", 2, "plan.inputs", "'alpha' or 'u'"),  # (nor to track.inputs)
    ],
)
def test_each_rule_names_file_line_and_key(tmp_path: Path, body: str, line: int, key: str,
                                           words: str) -> None:
    path = write(tmp_path, "name: t\n" + body)
    found = problems(path)
    assert len(found) == 1, found
    where, keypath, message = found[0].split(": ", 2)
    assert where == f"{path}:{line + 1}"
    assert keypath == key
    assert words in message


def test_a_boolean_hides_no_other_problem_of_its_section(tmp_path: Path) -> None:
    found = problems(write(tmp_path, "name: t\nplan:\n  substeps: true\n  dt: -1\n"))
    assert sorted(p.split(": ")[1] for p in found) == ["plan.dt", "plan.substeps"]


def test_a_spec_cannot_be_changed_after_validation(experiments: Path) -> None:
    from pydantic import ValidationError

    spec = load_spec(experiments / "explore.yaml")
    with pytest.raises(ValidationError):
        spec.plan.dt = 0.2  # type: ignore[misc]
    # Sequences are tuples, mappings refuse changes; config.yaml is the same.
    assert isinstance(spec.field.peaks, tuple) and isinstance(spec.track.ekf.states, tuple)
    assert load_spec(experiments / "explore.yaml").resolved() == spec.resolved()  # dumps as lists
    mixed = load_spec(experiments / "smoke.yaml", ["track.mismatch.params={m_b: 1.1}"])
    with pytest.raises(TypeError, match="cannot be changed"):
        mixed.track.mismatch.params["m_b"] = 2.0
    assert mixed.track.mismatch.params == {"m_b": 1.1} and hash(mixed.track.mismatch)
    assert yaml.safe_load(dump_spec(mixed))["track"]["mismatch"]["params"] == {"m_b": 1.1}
    assert copy.deepcopy(mixed).resolved() == pickle.loads(pickle.dumps(mixed)).resolved() == mixed.resolved()


def test_booleans_stay_valid_where_the_field_is_one(tmp_path: Path) -> None:
    s = load_spec(write(tmp_path, "name: t\nplan: {jit: true}\nconstraints: {u_box_in_alpha: false}\n"))
    assert s.plan.jit is True and s.constraints.u_box_in_alpha is False


def test_grid_file_rules(tmp_path: Path) -> None:
    np.save(tmp_path / "neg.npy", -np.ones((5, 5)))
    np.save(tmp_path / "flat.npy", np.ones(5))
    (tmp_path / "ok.csv").write_text("\n".join(",".join("1" for _ in range(4)) for _ in range(3)))
    assert "non-negative" in problems(write(tmp_path, "pdf: {kind: grid, file: neg.npy}\n"))[0]
    assert "2-D array" in problems(write(tmp_path, "pdf: {kind: grid, file: flat.npy}\n"))[0]
    np.save(tmp_path / "records.npy", np.zeros((3, 3), dtype=[("a", float), ("b", int)]))
    assert "not an array of numbers" in problems(write(tmp_path, "pdf: {kind: grid, file: records.npy}\n"))[0]
    (tmp_path / "text.npy").write_text("1,2\n3,4\n")
    (tmp_path / "folder.npy").mkdir()
    assert "not a NumPy .npy file" in problems(write(tmp_path, "pdf: {kind: grid, file: text.npy}\n"))[0]
    assert "is a directory" in problems(write(tmp_path, "pdf: {kind: grid, file: folder.npy}\n"))[0]
    spec = load_spec(write(tmp_path, "pdf: {kind: grid, file: ok.csv}\n"))
    assert spec.pdf.values().shape == (3, 4)
    assert Path(spec.pdf.file).is_absolute()  # config.yaml stays valid when copied elsewhere


def test_several_problems_are_all_reported(tmp_path: Path) -> None:
    found = problems(write(tmp_path, "plan:\n  dt: 0.3\n  bogus: 1\nseed: -1\n"))
    assert len(found) == 3


@pytest.mark.parametrize(
    ("text", "words"),
    [("", "empty"), ("plan: [1\n", "YAML error"),
     ("a: !!python/object/apply:os.system [ls]\n", "not allowed"),
     ("- 1\n- 2\n", "expected a mapping"), ("seed: 1\nseed: 2\n", "duplicate key"),
     # (these two were a RecursionError, exit 1, with no file or line)
     ("name: t\na: &a [*a]\n", ":2: YAML error: an alias inside the node it refers to"),
     ("plan: " + "[" * 5000 + "]" * 5000 + "\n", ":1: YAML error: nested too deeply")],
    ids=["empty", "syntax", "tag", "list", "duplicate", "recursive", "deep"],
)
def test_bad_yaml_is_one_clear_line(tmp_path: Path, text: str, words: str) -> None:
    found = problems(write(tmp_path, text))
    assert len(found) == 1 and words in found[0]
    assert found[0].startswith(str(tmp_path / "spec.yaml"))


def test_aliases_of_aliases_are_refused_where_they_explode(tmp_path: Path) -> None:
    # A "billion laughs" file (25 levels of 9 aliases): validate hung (the key-to-line walk, and
    # in a sweep file the description of each case).
    lines = ["name: t", "l0: &l0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, 25)]
    found = problems(write(tmp_path, "\n".join(lines) + "\n"))
    assert found == [f"{tmp_path / 'spec.yaml'}:8: YAML error: its aliases expand to more than 1,000,000 "
                     "values"]  # (l6: 9^7 values)
    few = problems(write(tmp_path, "\n".join(lines[:4]) + "\n"))  # shared, not exploding: read
    assert [p.split(": ")[1] for p in few] == ["l0", "l1", "l2"]  # (unknown keys, each once)


def test_missing_file(tmp_path: Path) -> None:
    assert "no such file" in problems(tmp_path / "nope.yaml")[0]


def test_set_overrides_nested_keys_parsed_as_yaml(tmp_path: Path) -> None:
    path = write(tmp_path, "name: t\n")
    s = load_spec(path, ["plan.dt=0.05", "track.Q=[1, 2, 3]", "model.params.L=0.1"])
    assert s.plan.dt == 0.05 and s.track.Q == (1.0, 2.0, 3.0) and s.model.params.L == 0.1


def test_one_override_may_be_a_plain_string(tmp_path: Path) -> None:
    assert load_spec(write(tmp_path, "name: t\n"), "plan.harmonics=6").plan.harmonics == 6


def test_a_rule_between_two_keys_blames_the_one_set_on_the_command_line(tmp_path: Path) -> None:
    path = write(tmp_path, "name: t\nplan:\n  horizon: 5.0\n  dt: 0.1\n")
    assert problems(path, ["plan.horizon=5.05"]) == [
        "--set: plan.horizon: dt = 0.1 does not divide the horizon 5.05"]
    assert problems(path, ["plan.dt=0.3"]) == ["--set: plan.dt: dt = 0.3 does not divide the horizon 5.0"]
    bad = write(tmp_path, "name: t\nplan:\n  horizon: 5.0\n  dt: 0.3\n", "bad.yaml")
    assert problems(bad) == [f"{bad}:4: plan.dt: dt = 0.3 does not divide the horizon 5.0"]
    assert problems(path, ["track.sample_time=0.5", "track.horizon=1.2"])[0].startswith(
        "--set: track.sample_time: 0.5 does not divide the horizon 1.2")


def test_a_value_with_a_newline_is_one_problem(tmp_path: Path) -> None:
    path = write(tmp_path, 'pdf: {kind: "a\\nb"}\n')
    assert problems(path) == [f"{path}:1: pdf.kind: pdf kind must be one of gaussian, mixture, uniform, grid"]


def test_rti_takes_a_control_horizon_shorter_than_the_horizon(tmp_path: Path) -> None:
    # hpipm holds the inputs past Tc since the hold rows have a width (tracking/backends.py).
    path = write(tmp_path, "name: t\ntrack:\n  horizon: 3.0\n  control_horizon: 2.0\n")
    assert load_spec(path, ["track.solver=rti"]).track.control_horizon == 2.0


def test_an_invalid_list_item_is_one_problem(tmp_path: Path) -> None:
    path = write(tmp_path, "name: t\n")
    (only,) = problems(path, ["track.ekf.states=[foo]"])
    assert only.startswith("--set: track.ekf.states.0: Input should be 'k_moment'")
    assert problems(path, ["track.ekf.states=[]"])[0].startswith("--set: track.ekf.states: ")


def test_set_with_bad_key_or_value_says_set(tmp_path: Path) -> None:
    path = write(tmp_path, "name: t\n")
    assert problems(path, ["plan.bogus=1"]) == ["--set: plan.bogus: unknown key"]
    assert problems(path, ["plan.dt=-1"])[0].startswith("--set: plan.dt:")
    assert "KEY=VALUE" in problems(path, ["plan.dt"])[0]
    # A value that is not YAML: one line (PyYAML's own text spans six, with a caret).
    (bad,) = problems(path, ["track.Q=[1,1"])
    assert bad.startswith("--set track.Q=[1,1: VALUE is not valid YAML: ") and "\n" not in bad
    assert "expected ',' or ']'" in bad


def test_deg_keys_are_degrees() -> None:
    s = load_spec_from({})
    box = s.constraints.box("alpha")
    assert box.hi[0] == pytest.approx(math.radians(50))
    assert box.lo[1] == pytest.approx(math.radians(1.2))


def test_schema_is_json_serialisable() -> None:
    import json

    schema = ExperimentSpec.model_json_schema()
    assert "plan" in schema["properties"]
    json.dumps(schema)


def test_experiments_are_commented_and_valid(experiments: Path) -> None:
    for name in ("paper", "physical", "smoke"):
        path = experiments / f"{name}.yaml"
        assert "#" in path.read_text()
        load_spec(path)
    paper = load_spec(experiments / "paper.yaml")
    # issue 10: the paper's u-mode plan breaks eq. 44; the spec plans and tracks in alpha with the
    # eq. 45 u box kept as an extra constraint (a departure listed in the spec's comments).
    assert paper.model.preset == "paper_literal" and paper.plan.inputs == "alpha"
    assert paper.constraints.u_box_in_alpha and paper.track.inputs == "alpha"
    assert (paper.plan.horizon, paper.plan.dt, paper.plan.harmonics) == (5.0, 0.1, 20)
    assert paper.plan.ergodic_weight == 20 and paper.plan.control_weight == 0.01
    assert (paper.track.horizon, paper.track.sample_time) == (1.5, 0.1)
    assert paper.track.Q == 0.9 and paper.track.R == 0.001
    assert yaml.safe_load((experiments / "paper.yaml").read_text())["pdf"]["mean"] == [3.0, 1.0]


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_nan_and_infinity_are_refused(tmp_path: Path, value: str) -> None:
    path = write(tmp_path, f"""\
        name: x
        track:
          rti_regularization: {value}
        """)
    (problem,) = problems(path)
    assert problem.startswith(f"{path}:3: track.rti_regularization:")


def test_set_dotted_is_the_one_path_for_overrides() -> None:
    from fishexp.config import apply_overrides, set_dotted

    data: dict = {"plan": {"dt": 0.1}, "name": "x"}
    assert set_dotted(data, "plan.initial_state.X", 2.0) == ("plan", "initial_state", "X")
    assert data["plan"] == {"dt": 0.1, "initial_state": {"X": 2.0}}
    with pytest.raises(ValueError, match="name is not a mapping"):
        set_dotted(data, "name.first", 1)
    with pytest.raises(ValueError, match="dotted key"):
        set_dotted(data, "plan..dt", 1)
    with pytest.raises(InputError, match=r"--set name\.first=1: name is not a mapping"):
        apply_overrides(data, ["name.first=1"])
    # Integer parts index lists: a mixture component's weight.
    data = {"pdf": {"components": [{"weight": 1.0}, {"weight": 2.0}]}}
    assert set_dotted(data, "pdf.components.1.weight", 5.0) == ("pdf", "components", "1", "weight")
    assert data["pdf"]["components"] == [{"weight": 1.0}, {"weight": 5.0}]
    set_dotted(data, "pdf.components.0", {"weight": 3.0})
    assert data["pdf"]["components"][0] == {"weight": 3.0}
    with pytest.raises(ValueError, match="list of 2: '2' is not an index"):
        set_dotted(data, "pdf.components.2.weight", 1.0)


def test_set_reaches_list_elements_and_their_errors_point_at_set(experiments: Path) -> None:
    mixture = experiments / "mixture.yaml"
    base = load_spec(mixture)
    spec = load_spec(mixture, ["pdf.components.0.weight=0.9"])
    assert spec.pdf.components[0].weight == 0.9
    assert spec.pdf.components[1:] == base.pdf.components[1:]
    assert problems(mixture, ["pdf.components.0.weight=-1"])[0].startswith("--set: pdf.components.0.weight:")
    # A list index below a key the file does not have: still --set's fault.
    assert problems(experiments / "smoke.yaml", ["track.Q.0=5"])[0].startswith("--set: track.Q")


def test_a_spec_prints_as_one_short_line(tmp_path: Path) -> None:
    spec = load_spec(write(tmp_path, "name: t\nplan: {horizon: 4.0, harmonics: 6}\n"))
    text = repr(spec)
    assert "\n" not in text and len(text) < 200 and text.startswith("ExperimentSpec(name='t', model=")
    assert "T=4 s" in text and "K=6" in text and str(spec) == text


def test_a_rule_inside_a_section_the_file_leaves_out_names_the_section(tmp_path: Path) -> None:
    # track.duration defaults to plan.horizon: 1e6 s is too many plant steps for track.csv.
    path = write(tmp_path, "name: t\nplan: {horizon: 1.0e+6, dt: 10}\n")
    (only,) = problems(path)
    assert only.startswith(f"{path}:1: track.duration: 1e+06 s is 2e+07 plant steps")


def test_an_amplitude_box_beyond_eq23s_range_is_refused(tmp_path: Path) -> None:
    """Eq. 23's thrust u1(alpha0, alpha_a) rises with the amplitude up to the bound the message
    names and falls beyond it (checked on the model's own u(alpha)); 300 deg was accepted."""
    import math

    import numpy as np

    from fishexp.model import alpha_to_u

    path = write(tmp_path, "name: t\nconstraints: {alpha_a_deg: [1.2, 300.0]}\n")
    (only,) = problems(path)
    assert only.startswith(f"{path}:2: constraints.alpha_a_deg: up to 300 deg with |alpha0| up to 50 deg")
    top = float(only.split("alpha_a below ")[1].split(" deg")[0])
    u1 = [float(np.asarray(alpha_to_u(math.radians(50.0), math.radians(a))[0]))
          for a in (top - 1, top, top + 1)]
    assert u1[0] < u1[1] and u1[2] < u1[1]  # the peak of thrust in the amplitude
    assert load_spec(write(tmp_path, "name: t\nconstraints: {alpha_a_deg: [1.2, 85.0]}\n"))
