"""Start-up time of Taichi 1.7.4's Python front end, without changing what it produces.

With the offline cache warm, a new process still runs Taichi's Python AST transformer over every
kernel (the cache key is a hash of the IR it builds). Profiled on the rollout, reset, upload and
scene kernels, more than half of that transform went into a few things whose results never change
within a process:

* ``ASTTransformerContext.get_pos_info``: for each of ~34 000 visited AST nodes Taichi formats the
  node's source position (file, line, the source line and a ``^^^`` hint, each run through
  ``textwrap.TextWrapper``) for error messages. A ti.func inlined k times and every ti.static loop
  revisit the same nodes: ~6 000 of the 34 000 positions are distinct. Memoised per position.
* ``TextWrapper(width=80).wrap`` of those lines: a line that fits in 80 columns comes back as
  itself less its trailing blanks. That case is answered directly (``_FastWrapper``); any other
  text goes to TextWrapper.
* ``textwrap.fill(line, tabsize=4, width=9999)`` of every source line of a kernel or ti.func, once
  per call site, which Taichi does to expand tabs before parsing (~2 650 lines per start): the same
  one-line answer, through ``_FastWrapper``.
* ``getsourcelines`` / ``getsourcefile`` of each ti.func, once per call site (335 per process),
  and ``inspect.getframeinfo`` once per decorated function (``_inside_class``): memoised per
  function, and the one source line read from ``linecache`` directly.

Each replacement returns exactly what Taichi's own code returns (tests/test_taichi_frontend.py
holds them to that), so the IR, the offline-cache key and every error message are unchanged. The
package pins taichi==1.7.4; on any other version nothing is replaced.
"""

import functools
import linecache
import sys
import textwrap

import taichi as ti

TAICHI_VERSION = (1, 7, 4)
_WS_TO_SPACE = {ord(c): " " for c in "\t\n\x0b\x0c\r"}
_MEMO_LIMIT = 200_000  # positions (this package's kernels have ~6 000)


class _FastWrapper(textwrap.TextWrapper):
    """TextWrapper whose ``wrap`` answers text that fits in one line without splitting it into
    chunks (the same result: TextWrapper keeps leading blanks of a first line and drops trailing
    ones). Any ``width`` and ``tabsize`` (Taichi uses 80, and 9999 with tabsize 4); with any other
    option than its default it is TextWrapper."""

    def _defaults(self) -> bool:
        return (self.expand_tabs and self.replace_whitespace and self.drop_whitespace
                and not (self.initial_indent or self.subsequent_indent or self.fix_sentence_endings)
                and self.max_lines is None)

    def wrap(self, text):
        if self._defaults():
            munged = text.expandtabs(self.tabsize).translate(_WS_TO_SPACE)
            if len(munged) <= self.width and munged.isascii():
                line = munged.rstrip(" ")
                return [line] if line else []
        return super().wrap(text)


class _Textwrap:
    """What Taichi's kernel_impl uses of the textwrap module (``fill``, ``dedent``), with ``fill``
    through _FastWrapper: ``textwrap.fill(text, **kw)`` is ``TextWrapper(**kw).fill(text)``."""

    dedent = staticmethod(textwrap.dedent)

    @staticmethod
    def fill(text, **kwargs):
        return _FastWrapper(**kwargs).fill(text)


def _memoised_pos_info(original):
    memo = {}

    def get_pos_info(self, node):
        body = getattr(node, "body", None)
        key = (self.file, self.lineno_offset, self.indent, self.func.func.__name__, type(node),
               node.lineno, node.end_lineno, node.col_offset, node.end_col_offset,
               body[0].lineno if isinstance(body, list) and body else None)
        info = memo.get(key)
        if info is None:
            if len(memo) >= _MEMO_LIMIT:  # a long session compiling many kernels: start again
                memo.clear()
            info = memo[key] = original(self, node)
        return info

    get_pos_info.original = original
    return get_pos_info


def _inside_class_fast(patterns):
    def _inside_class(level_of_class_stackframe):
        # Taichi's version: inspect.getframeinfo(frame)[3][0], the frame's current source line
        try:
            frame = sys._getframe(level_of_class_stackframe)
            line = linecache.getline(frame.f_code.co_filename, frame.f_lineno).strip()
        except ValueError:  # no such frame
            return False
        return any(p.match(line) for p in patterns)

    return _inside_class


def install() -> bool:
    """Replace the five pieces (once per process); False where Taichi is not 1.7.4."""
    if tuple(ti.__version__) != TAICHI_VERSION:
        return False
    from taichi.lang import kernel_impl
    from taichi.lang.ast import ast_transformer_utils as utils

    ctx = utils.ASTTransformerContext
    if hasattr(ctx.get_pos_info, "original"):
        return True
    ctx.get_pos_info = _memoised_pos_info(ctx.get_pos_info)
    utils.TextWrapper = _FastWrapper
    kernel_impl.textwrap = _Textwrap
    kernel_impl.getsourcelines = functools.lru_cache(maxsize=4096)(kernel_impl.getsourcelines)
    kernel_impl.getsourcefile = functools.lru_cache(maxsize=4096)(kernel_impl.getsourcefile)
    fast = _inside_class_fast(kernel_impl._KERNEL_CLASS_STACKFRAME_STMT_RES)
    fast.original = kernel_impl._inside_class
    kernel_impl._inside_class = fast
    return True
