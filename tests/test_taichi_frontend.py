"""ti_vehsim.taichi_frontend: faster start-up of Taichi's Python front end, with identical results.

Each replacement is held to Taichi's own code: the wrapper to TextWrapper, the memoised position
info to Taichi's, the class check to Taichi's, and the whole to the same offline-cache key (a kernel
compiled without the replacements is loaded, not recompiled, with them).
"""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import taichi as ti
from hypothesis import given, settings
from hypothesis import strategies as st
from taichi.lang import kernel_impl
from taichi.lang.ast import ast_transformer_utils as utils

from ti_vehsim import taichi_frontend
from ti_vehsim.engine.batch import ensure_init
from ti_vehsim.model.maths import atan, clamp, sincos


@pytest.fixture(autouse=True)
def _installed():
    """The replacements in place (idempotent) for the tests that check them, which may run on their own."""
    taichi_frontend.install()


def test_installed_once_on_taichi_174():
    assert taichi_frontend.install() is True
    assert taichi_frontend.install() is True  # a second call changes nothing
    assert hasattr(utils.ASTTransformerContext.get_pos_info, "original")
    assert not hasattr(utils.ASTTransformerContext.get_pos_info.original, "original")  # not wrapped twice
    assert utils.TextWrapper is taichi_frontend._FastWrapper
    assert kernel_impl.textwrap is taichi_frontend._Textwrap


_TEXT = st.text(alphabet=st.sampled_from(list("ab_=(),.:^-+ \t") + ["\u00e9", "\u00a0", "\r", "\x0c"]),
                max_size=170)


@settings(max_examples=1500, deadline=None)
@given(_TEXT)
def test_fast_wrapper_wraps_as_textwrapper(text):
    assert taichi_frontend._FastWrapper(width=80).wrap(text) == textwrap.TextWrapper(width=80).wrap(text)


@settings(max_examples=1500, deadline=None)
@given(_TEXT)
def test_fast_fill_of_source_lines_is_textwraps(text):
    # Taichi's kernel_impl fills every source line with these options before parsing it
    assert taichi_frontend._Textwrap.fill(text, tabsize=4, width=9999) == textwrap.fill(text, tabsize=4, width=9999)


def test_fast_fill_of_this_package_source_is_textwraps():
    import pathlib

    import ti_vehsim

    for path in sorted(pathlib.Path(ti_vehsim.__file__).parent.rglob("*.py")):
        for line in path.read_text().splitlines(keepends=True):
            assert (taichi_frontend._Textwrap.fill(line, tabsize=4, width=9999)
                    == textwrap.fill(line, tabsize=4, width=9999)), (path.name, line)


def test_fast_wrapper_edges():
    plain = textwrap.TextWrapper(width=80)
    fast = taichi_frontend._FastWrapper(width=80)
    for text in ["", " ", "    x = 1   ", "x" * 80, "x" * 81, " " * 79 + "y", "\tx\t", "  ^^^^  ",
                 "a " * 40, "a " * 41, "        s.vx += dt * (ax + s.yaw_rate * s.vy)" + " " * 60]:
        assert fast.wrap(text) == plain.wrap(text), repr(text)


@ti.func
def _twice(x):
    s, c = sincos(x)
    return clamp(atan(s * c), -1.0, 1.0)


@ti.kernel
def _probe(x: ti.types.ndarray(), out: ti.types.ndarray()):
    for i in range(x.shape[0]):
        acc = 0.0
        for k in ti.static(range(3)):  # the same nodes visited three times: memo hits
            acc += _twice(x[i] + k)
        out[i] = acc + _twice(-x[i])


def test_memoised_position_info_is_taichis(monkeypatch):
    ensure_init("cpu", "f64")
    memoised = utils.ASTTransformerContext.get_pos_info
    seen = []

    def checked(self, node):
        got = memoised(self, node)
        assert got == memoised.original(self, node)
        seen.append(got)
        return got

    monkeypatch.setattr(utils.ASTTransformerContext, "get_pos_info", checked)
    x = np.linspace(-3.0, 3.0, 7)
    out = np.zeros_like(x)
    _probe(x, out)
    assert len(seen) > len(set(seen)) > 50  # positions repeat, and there are many of them
    assert any("^" in s and "line" in s for s in seen)
    want = sum(np.clip(np.arctan(np.sin(x + k) * np.cos(x + k)), -1, 1) for k in range(3))
    want += np.clip(np.arctan(np.sin(-x) * np.cos(-x)), -1, 1)
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)


def test_class_check_is_taichis(monkeypatch):
    fast = kernel_impl._inside_class
    answers = []

    def checked(level_of_class_stackframe):
        got = fast(level_of_class_stackframe + 1)  # one frame deeper here
        assert got == fast.original(level_of_class_stackframe + 1)
        answers.append(got)
        return got

    monkeypatch.setattr(kernel_impl, "_inside_class", checked)

    @ti.data_oriented
    class Holder:
        @ti.kernel
        def k(self) -> ti.i32:
            return 1

    @ti.kernel
    def free() -> ti.i32:
        return 2

    @ti.func
    def f(x):
        return x

    assert Holder and free and f
    assert True in answers and False in answers


_CACHE_SCRIPT = r"""
import sys
import taichi as ti
if sys.argv[2] == "fast":
    from ti_vehsim.taichi_frontend import install
    assert install()

@ti.func
def g(x):
    y = 0.0
    for k in ti.static(range(4)):
        y += ti.sin(x * k) if k % 2 else ti.cos(x + k)
    return y

@ti.kernel
def kern(n: ti.i32) -> ti.f64:
    acc = 0.0
    for i in range(n):
        acc += g(i * 0.5) + g(-i * 0.25)
    return acc

ti.init(arch=ti.cpu, default_fp=ti.f64, offline_cache=True, offline_cache_file_path=sys.argv[1],
        log_level=ti.WARN)
print("RESULT", repr(kern(50)))
"""


def test_same_offline_cache_key(tmp_path):
    """Compiled by plain Taichi, then loaded - not recompiled - with the replacements installed."""
    cache = tmp_path / "cache"
    script = tmp_path / "kern.py"
    script.write_text(_CACHE_SCRIPT)
    results = []
    for mode in ("plain", "fast"):
        proc = subprocess.run([sys.executable, str(script), str(cache), mode], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        results.append([line for line in proc.stdout.splitlines() if line.startswith("RESULT")])
        kernels = sorted(p.name for p in cache.iterdir() if p.suffix == ".tic")
        assert len(kernels) == 1, kernels  # the second run found the first run's kernel
    assert results[0] == results[1] and results[0]


def test_fast_wrapper_with_other_options_is_textwrapper():
    for opts in ({"initial_indent": "> "}, {"drop_whitespace": False}, {"max_lines": 1}, {"width": 10},
                 {"fix_sentence_endings": True}, {"expand_tabs": False}):
        for text in ["  a b  ", "x. y", "\tq\t", "word " * 5]:
            assert (taichi_frontend._FastWrapper(**opts).wrap(text)
                    == textwrap.TextWrapper(**opts).wrap(text)), (opts, text)
