"""Property tests of the scenario loader: whatever a user writes, loading either returns a
:class:`Scenario` or raises :class:`ScenarioError` naming the file: never any other exception.

The shipped scenarios (``comparisons/scenarios/*.toml``) are mutated at random: keys deleted,
values replaced by TOML values of other types, nan/inf, huge or negative numbers, random strings;
random ``--set KEY=VALUE`` overrides (existing and made-up key paths, valid and invalid values)
and variants; random bytes as a file. Validation only: meshing or assembling is made to fail
here, so a validation that built a mesh would show up as an error.
"""
from __future__ import annotations

import copy
import json
import math
import tomllib
from datetime import date, datetime, time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

import sadacs.components
import sadacs.fe
from sadacs.scenario import Scenario, ScenarioError, load_scenario, parse_scenario

LIB = Path(__file__).resolve().parents[1] / "comparisons" / "scenarios"
FILES = {p.stem: p for p in sorted(LIB.glob("*.toml"))}
RAWS = {k: tomllib.loads(p.read_text()) for k, p in FILES.items()}

# derandomized, no example database or patch files written into the checkout
SETTINGS = settings(max_examples=100, deadline=None, derandomize=True, database=None,
                    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@pytest.fixture(autouse=True, scope="module")
def no_meshing():
    """Validation must not mesh, assemble or build a component."""
    mp = pytest.MonkeyPatch()

    def refuse(*args, **kwargs):
        raise AssertionError("scenario validation built a mesh")

    for mod, name in ((sadacs.fe, "box_mesh"), (sadacs.fe, "assemble"), (sadacs.components, "box_component")):
        mp.setattr(mod, name, refuse)
    yield
    mp.undo()


# -- TOML values and their text -------------------------------------------------------------

SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, -1e-300, 5e-324, 0, 0.0, -0.0, -1, -1.0,
           2**63 - 1, -2**63, 10**12, 1e20, 90, 180.0, 360, 1e-12, 0.5]

scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-2**63, max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(SPECIAL),
    st.text(max_size=12),
    st.sampled_from(["auto", "box", "rigid", "hex27", "x-", "123", "313", "table", "slew", "gimbal_pd",
                     "hub.port", "panel.root", "3", "true", "nan"]),
    st.datetimes(min_value=datetime(1, 1, 1), max_value=datetime(9999, 12, 31)),
    st.dates(),
    st.times(),
)
toml_values = st.recursive(
    scalars,
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(min_size=1, max_size=6), kids, max_size=3),
    max_leaves=8)


def _key(k: str) -> str:
    return _string(k)


def _string(s: str) -> str:
    # JSON escapes are TOML basic-string escapes; TOML also forbids a raw DEL
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_text(v) -> str:
    """A value as inline TOML text (what --set takes and a file holds)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (datetime, date, time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_text(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_document(raw: dict) -> str:
    return "".join(f"{_key(k)} = {toml_text(v)}\n" for k, v in raw.items())


# -- mutations of the shipped scenarios -----------------------------------------------------

def all_paths(node, prefix=()):
    """Every key path below ``node`` (tuples of keys and indices)."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        yield prefix + (k,)
        yield from all_paths(v, prefix + (k,))


def _parent(raw, path):
    node = raw
    for k in path[:-1]:
        node = node[k]
    return node


def _scaled(v, f):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return f
    if isinstance(v, int) and isinstance(f, int):
        return max(-2**63, min(2**63 - 1, v * f))
    return v * f


@st.composite
def mutated(draw):
    name = draw(st.sampled_from(sorted(RAWS)))
    raw = copy.deepcopy(RAWS[name])
    for _ in range(draw(st.integers(1, 3))):
        paths = list(all_paths(raw))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, last = _parent(raw, path), path[-1]
        op = draw(st.sampled_from(["delete", "value", "special", "string", "scale", "grow"]))
        if op == "delete":
            del parent[last]
        elif op == "value":
            parent[last] = draw(toml_values)
        elif op == "special":
            parent[last] = draw(st.sampled_from(SPECIAL))
        elif op == "string":
            parent[last] = draw(st.text(max_size=20))
        elif op == "scale":
            parent[last] = _scaled(parent[last], draw(st.sampled_from([-1, 10**6, 10**9, 1e300, -1e300, 1e-300, 0])))
        else:                               # a list grows, a table gains a key
            if isinstance(parent[last], list):
                parent[last].append(draw(toml_values))
            elif isinstance(parent[last], dict):
                parent[last][draw(st.text(min_size=1, max_size=6))] = draw(toml_values)
            else:
                parent[last] = [parent[last], draw(toml_values)]
    return name, raw


def _check(load, source):
    try:
        sc = load()
    except ScenarioError as e:
        msg = str(e)
        assert msg, "empty message"
        for line in msg.splitlines():
            assert line.startswith(f"{source}: "), msg     # names the file on every line
        return None
    assert isinstance(sc, Scenario)
    return sc


@SETTINGS
@given(mutated())
def test_mutated_documents_validate_or_refuse(case):
    name, raw = case
    _check(lambda: parse_scenario(raw, source=f"{name}.toml", clip_modes=False), f"{name}.toml")


@settings(SETTINGS, max_examples=60)
@given(case=mutated(), variant=st.one_of(st.none(), st.just("ci"), st.text(max_size=4)))
def test_mutated_files_load_or_refuse(tmp_path, case, variant):
    """The whole path: the mutated document written as a TOML file, read, a variant applied."""
    name, raw = case
    path = tmp_path / f"{name}.toml"
    path.write_text(toml_document(raw), encoding="utf-8")
    assert tomllib.loads(path.read_text(encoding="utf-8")).keys() == raw.keys()    # the writer is faithful
    _check(lambda: load_scenario(path, [], variant), str(path))


def _dotted(path):
    return ".".join(str(k) for k in path)


KEYS = {name: [_dotted(p) for p in all_paths(raw)] for name, raw in RAWS.items()}
key_part = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789-", min_size=0, max_size=8)


@st.composite
def override(draw, name):
    existing = KEYS[name]
    key = draw(st.one_of(
        st.sampled_from(existing),                                           # an existing key path
        st.sampled_from(existing).map(lambda k: k + ".x"),                   # through a value
        st.lists(key_part, min_size=1, max_size=4).map(".".join),            # made up
        st.sampled_from(["solver.step", "solver.duration", "reference.step", "hinges.0.angles",
                         "components.plate.divisions", "loads.drive.profile.peak", "variants.ci.overrides",
                         "bodies.-1.name", "controllers.9.kp"])))
    value = draw(st.one_of(toml_values.map(toml_text), st.text(max_size=12)))
    sep = draw(st.sampled_from(["=", "=", "=", " = ", ""]))
    return f"{key}{sep}{value}"


@st.composite
def set_case(draw):
    name = draw(st.sampled_from(sorted(FILES)))
    overrides = draw(st.lists(override(name), max_size=3))
    variant = draw(st.one_of(st.none(), st.sampled_from(sorted(RAWS[name].get("variants", {}))), st.text(max_size=4)))
    return name, overrides, variant


@SETTINGS
@given(set_case())
def test_random_overrides_load_or_refuse(case):
    name, overrides, variant = case
    _check(lambda: load_scenario(FILES[name], overrides, variant), str(FILES[name]))


@settings(SETTINGS, max_examples=60)
@given(data=st.one_of(st.binary(max_size=64),
                      st.text(max_size=64).map(lambda s: s.encode("utf-8")),
                      st.sampled_from(sorted(FILES)).flatmap(
                          lambda n: st.integers(0, len(FILES[n].read_bytes())).map(
                              lambda k, n=n: FILES[n].read_bytes()[:k]))))         # a truncated file
def test_random_bytes_load_or_refuse(tmp_path, data):
    path = tmp_path / "case.toml"
    path.write_bytes(data)
    _check(lambda: load_scenario(path), str(path))
