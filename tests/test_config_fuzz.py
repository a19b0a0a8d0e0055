"""Fuzz every config loader: whatever the bytes, the result is a config or a ConfigError.

Random bytes, shipped files mutated as text (characters deleted, inserted, lines duplicated or
swapped) and as data (a value anywhere replaced by another of any type, keys added or
dropped). Derandomized, so a failure reproduces on every run; bounded to a few seconds each.
"""

import contextlib
import copy
import shutil
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from config import CONFIG_DIR, DEFAULT_CRANE, ConfigError, load_crane
from runtime.core.chain import load_controller
from runtime.core.paths import load_path
from runtime.service.run_config import load_run_config

AXES = ("slew", "main", "knuckle")
CRANE = load_crane()
CTRL = CONFIG_DIR / "controllers" / "path_p_ff.yaml"
SHIPPED = {
    "crane": DEFAULT_CRANE.read_text(),
    "controller": CTRL.read_text(),
    "anti_swing": (CONFIG_DIR / "controllers" / "anti_swing_3d_pf.yaml").read_text(),
    # the controller named absolutely, so the file may be written anywhere
    "run": (CONFIG_DIR / "run" / "sim.yaml")
    .read_text()
    .replace("../controllers/path_p_ff.yaml", str(CTRL)),
    "path": (CONFIG_DIR / "paths" / "demo.yaml").read_text(),
}
_DIR = Path(tempfile.mkdtemp(prefix="config-fuzz-"))

FUZZ = settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(autouse=True, scope="module")
def _remove_fuzz_dir():
    yield
    shutil.rmtree(_DIR, ignore_errors=True)


def _file(data: bytes) -> Path:
    p = _DIR / "fuzz.yaml"
    p.write_bytes(data)
    return p


LOADERS = {
    "crane": lambda data: load_crane(_file(data)),
    "controller": lambda data: load_controller(_file(data)),
    "anti_swing": lambda data: load_controller(_file(data)),
    "run": lambda data: load_run_config(_file(data)),
    "path": lambda data: load_path(_file(data), CRANE, AXES),
    # path text as an operator sends it over the network (decoded by the command server)
    "path_text": lambda data: load_path(
        "<net>", CRANE, AXES, text=data.decode("utf-8", "surrogateescape")
    ),
}


def only_config_errors(kind: str, data: bytes) -> None:
    with contextlib.suppress(ConfigError):
        LOADERS[kind](data)


# ---- strategies ------------------------------------------------------------------------------
NAMES = ["name", "type", "params", "axis", "axes", "connect", "outputs", "inputs", "points"]
NAMES += ["rt", "cpus", "speed", "main", "slew", "kp", "hal", "sim", "pose", "crane_id", "<<"]
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**450), max_value=10**450),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from([*NAMES, "u_slew", "x_main", "path.x_ref_main", "u_slew@prev", "<axis>"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.sampled_from(NAMES), st.text(max_size=8)), inner, max_size=4),
    ),
    max_leaves=12,
)


def _nodes(tree, path=()):
    yield path
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _nodes(v, (*path, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _nodes(v, (*path, i))


@st.composite
def data_mutations(draw, text: str) -> bytes:
    """The shipped file's data with one to three subtrees replaced, dropped or added."""
    tree = copy.deepcopy(yaml.safe_load(text))
    for _ in range(draw(st.integers(1, 3))):
        paths = list(_nodes(tree))
        path = draw(st.sampled_from(paths))
        if not path:
            tree = draw(values)
            continue
        parent = tree
        for step in path[:-1]:
            parent = parent[step]
        op = draw(st.sampled_from(["replace", "drop", "add"]))
        if op == "replace":
            parent[path[-1]] = draw(values)
        elif op == "drop":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(NAMES))] = draw(values)
        else:
            parent.insert(draw(st.integers(0, len(parent))), draw(values))
    return yaml.safe_dump(tree, allow_unicode=draw(st.booleans())).encode("utf-8", "surrogatepass")


@st.composite
def text_mutations(draw, text: str) -> bytes:
    """The shipped file's bytes with characters deleted or inserted, lines moved or doubled."""
    data = text.encode()
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["delete", "insert", "dup_line", "swap_lines", "truncate"]))
        i = draw(st.integers(0, len(data)))
        if op == "delete":
            data = data[:i] + data[i + draw(st.integers(1, 40)) :]
        elif op == "insert":
            junk = draw(
                st.one_of(
                    st.binary(max_size=8),
                    st.sampled_from(
                        [b"[", b"{", b"]", b": ", b"\n  ", b"- ", b"&a ", b"*a", b"!!"]
                    ),
                    st.sampled_from([b"9" * 400, b"0x" + b"f" * 5000, b"1e999", b"\xff\xfe"]),
                )
            )
            data = data[:i] + junk + data[i:]
        elif op == "truncate":
            data = data[:i]
        else:
            lines = data.splitlines(keepends=True)
            if len(lines) < 2:
                continue
            a, b = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            if op == "dup_line":
                lines.insert(b, lines[a])
            else:
                lines[a], lines[b] = lines[b], lines[a]
            data = b"".join(lines)
    return data


KINDS = sorted(LOADERS)


def _source(kind: str) -> str:
    return SHIPPED["path" if kind == "path_text" else kind]


@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(data=st.binary(max_size=512))
def test_random_bytes_give_a_config_error(kind, data):
    only_config_errors(kind, data)


@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(st.data())
def test_mutated_yaml_text_gives_a_config_or_a_config_error(kind, data):
    only_config_errors(kind, data.draw(text_mutations(_source(kind))))


@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(st.data())
def test_mutated_yaml_data_gives_a_config_or_a_config_error(kind, data):
    only_config_errors(kind, data.draw(data_mutations(_source(kind))))


@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(doc=values)
def test_random_yaml_documents_give_a_config_error(kind, doc):
    only_config_errors(kind, yaml.safe_dump(doc).encode("utf-8", "surrogatepass"))
