"""Hostile input at the public entry points: whatever comes in, the answer is ok (and an ok plan
passes the verifier and bench/fuzz.py's own dense check) or a typed project error naming what
is wrong; never another exception. bench/fuzz.py runs the same targets at scale, forked with
time and memory caps; these are its contract, in-process, on small bounded inputs (fixed
examples: derandomized, no database, no shrinking)."""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import yaml
from conftest import REPO_ROOT
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(REPO_ROOT / "bench"))
import fuzz  # noqa: E402

from needle_driver.protocol import frame_checksum  # noqa: E402

# No shrinking: a failure reports the example found, in bounded time (bench/fuzz.py shrinks).
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.generate],
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
BUNDLED = [p.read_text() for p in fuzz.BUNDLED]
CALIBRATION = fuzz.CALIBRATION_TEXT.decode()

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-0.2, max_value=0.2),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.sampled_from([1e308, -1e308, 1e300, 1e-300, 5e-324, -0.0, 1e3, 1e-30]),
)
hostile = st.one_of(numbers, st.none(), st.booleans(), st.text(max_size=8),
                    st.lists(numbers, max_size=4), st.dictionaries(st.text(max_size=4), numbers,
                                                                   max_size=2))


def outcome_of(case: fuzz.Case) -> fuzz.Outcome:
    with tempfile.TemporaryDirectory() as directory:
        return fuzz.run_in_process(case, Path(directory))


def assert_contract(case: fuzz.Case) -> None:
    outcome = outcome_of(case)
    assert outcome.kind in ("ok", "refused"), (
        f"{case.target} {case.label}: {outcome.kind} ({outcome.where}): {outcome.detail[:600]}"
        f"\n{outcome.trace[-2000:]}\ninput: {fuzz._preview(case)}")


def _replaced(document: dict, choice: int, value) -> dict:
    paths = [p for p in fuzz.leaf_paths(document) if p]
    return fuzz.set_path(document, paths[choice % len(paths)], value)


@SETTINGS
@given(st.sampled_from(BUNDLED), st.integers(0, 10**6), hostile,
       st.sampled_from(["yaml", "json"]))
def test_a_scenario_with_a_hostile_value_plans_or_names_the_field(text, choice, value, form):
    document = _replaced(yaml.safe_load(text), choice, value)
    try:
        body = (json.dumps(document) if form == "json" else yaml.safe_dump(document)).encode()
    except (TypeError, ValueError):
        body = yaml.safe_dump(document).encode()
    assert_contract(fuzz.Case("scenario", 0, "value", {"scenario.yaml": body},
                              {"mode": "lookahead"}))


@SETTINGS
@given(st.sampled_from(BUNDLED), st.integers(0, 10**6),
       st.one_of(st.binary(min_size=1, max_size=4), st.sampled_from(fuzz.BAD_BYTES),
                 st.sampled_from(fuzz.TEXT_INSERTS).map(str.encode),
                 st.integers(1, 600).map(lambda n: ("[" * n + "]" * n).encode())),
       st.booleans())
def test_a_damaged_scenario_file_plans_or_names_the_field(text, at, inserted, cut):
    body = text.encode()
    at %= len(body) + 1
    body = body[:at] if cut else body[:at] + inserted + body[at:]
    assert_contract(fuzz.Case("scenario", 0, "text", {"scenario.yaml": body},
                              {"mode": "lookahead"}))


coordinate = st.floats(min_value=-0.15, max_value=0.15)


@st.composite
def small_scenarios(draw):
    dimensions = draw(st.sampled_from([2, 3]))
    point = st.lists(coordinate, min_size=dimensions, max_size=dimensions)
    document = {
        "needle": {"min_radius": draw(st.one_of(st.floats(0.005, 0.2), numbers))},
        "entry": {"position": draw(point),
                  "direction": draw(st.lists(st.floats(-1.0, 1.0), min_size=dimensions,
                                             max_size=dimensions))},
        "waypoints": draw(st.lists(point, min_size=1, max_size=3)),
    }
    if draw(st.booleans()):
        far = draw(st.sampled_from([1e3, 1e300, 1.797e308]))
        document["waypoints"].append([far] + [0.0] * (dimensions - 1))
    if draw(st.booleans()):
        document["obstacles"] = [
            {"vertices": [[c + draw(st.floats(-0.003, 0.003)) for c in centre]
                          for _ in range(dimensions + 2)]}
            for centre in draw(st.lists(point, min_size=1, max_size=2))]
        document["margin"] = draw(st.floats(0.0, 0.002))
    return document


@SETTINGS
@given(small_scenarios())
def test_a_small_scenario_plans_verified_or_names_the_field(document):
    body = yaml.safe_dump(document).encode()
    assert_contract(fuzz.Case("scenario", 0, "generated", {"scenario.yaml": body},
                              {"mode": "lookahead"}))


@settings(SETTINGS, max_examples=40)  # a weak model's plans take up to 0.5 s
@given(st.sampled_from(["a", "b", "c", "max_force", "force_range", "source"]), hostile,
       st.just("gentle.yaml"))
def test_a_calibration_with_a_hostile_value_plans_or_names_the_file(key, value, scenario):
    document = yaml.safe_load(CALIBRATION)
    document[key] = value
    body = yaml.safe_dump(document).encode()
    assert_contract(fuzz.Case("calibration", 0, key, {"calibration.yaml": body},
                              {"scenario": scenario}))


@st.composite
def forged_plans(draw):
    request, segments = draw(st.sampled_from(fuzz.real_plans()))
    forged = [fuzz.segment_dict(s) for s in segments]
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(forged) - 1))
        name = draw(st.sampled_from(fuzz.SEGMENT_FIELDS))
        value = draw(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                               st.sampled_from([1e308, 1e-300, -0.0, 0.0, 5e-324])))
        if isinstance(forged[i][name], list):
            forged[i][name][draw(st.integers(0, len(forged[i][name]) - 1))] = value
        else:
            forged[i][name] = value
    if draw(st.booleans()):
        forged = forged[: draw(st.integers(0, len(forged)))]
    return json.dumps({"request": fuzz.request_dict(request), "segments": forged}).encode()


@SETTINGS
@given(forged_plans())
def test_a_forged_plan_gets_a_verdict_naming_each_problem(body):
    assert_contract(fuzz.Case("verify", 0, "forged", {"plan.json": body}, {}))


PROTOCOL = fuzz._protocol()


@st.composite
def frames(draw):
    """A frame the decoder's message would accept (its ID, length and a good checksum over
    any payload), then maybe damaged: an extended ID, another ID or length, a flipped bit."""
    decoder = draw(st.sampled_from(sorted(fuzz.DECODERS)))
    message = PROTOCOL.messages[decoder]
    frame_id, extended = message.frame_id, False
    data = bytearray(draw(st.binary(min_size=message.length, max_size=message.length)))
    data[-1] = frame_checksum(frame_id, bytes(data))
    damage = draw(st.sampled_from(["none", "extended", "id", "length", "flip"]))
    if damage == "extended":
        extended = True
        frame_id = draw(st.one_of(st.just(frame_id), st.integers(0, (1 << 29) - 1)))
    elif damage == "id":
        frame_id = draw(st.integers(0, (1 << 11) - 1))
    elif damage == "length":
        data = data + draw(st.binary(min_size=1, max_size=4)) if draw(st.booleans()) \
            else data[: draw(st.integers(0, len(data) - 1))]
    elif damage == "flip":
        data[draw(st.integers(0, len(data) - 1))] ^= 1 << draw(st.integers(0, 7))
    return {"id": frame_id, "extended": extended, "data": data.hex(), "decoder": decoder}


@SETTINGS
@given(frames())
def test_a_can_frame_decodes_within_the_dbc_or_names_the_frame(params):
    assert_contract(fuzz.Case("can", 0, "frame", {}, params))


@SETTINGS
@given(st.sampled_from(["closed", "killed"]),
       st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 7)), min_size=1, max_size=3),
       st.one_of(st.none(), st.integers(8, 10**6)))
def test_a_damaged_recording_reads_as_written_or_names_the_damage(name, flips, cut):
    data = bytearray(fuzz.real_recordings()[name][0])
    for at, bit in flips:
        data[at % len(data)] ^= 1 << bit
    if cut is not None:
        data = data[: 8 + cut % (len(data) - 8)]
    assert_contract(fuzz.Case("recording", 0, "damaged", {"session.mcap": bytes(data)},
                              {"original": name}))


def test_the_contract_checks_can_fail():
    # The harness's own checks reject what they must: an unnamed refusal, a forged plan the
    # dense check sees through, a frame outside the DBC.
    assert not fuzz.names_what("internal planner error", fuzz.SCENARIO_NAMES)
    assert fuzz.names_what("waypoints[2]: not finite: [nan, 0.0]", fuzz.SCENARIO_NAMES)
    assert not fuzz.names_what("waypoints[2]: " + "x" * fuzz.MESSAGE_LIMIT, fuzz.SCENARIO_NAMES)
    request, segments = fuzz.real_plans()[0]
    model = fuzz.load_calibration(fuzz.default_calibration_path())
    assert fuzz.dense_check(segments, request, model) == []
    moved = [fuzz.replace(segments[-1], length=segments[-1].length * 1.001)]
    assert fuzz.dense_check((*segments[:-1], *moved), request, model)
    bent = fuzz.replace(segments[0], curvature=2.0 / request.min_radius)
    assert any("1/min_radius" in p for p in fuzz.dense_check((bent,), request, model))
