"""Content digests: a key for what a block computes, so that a compiled problem is never stale.

:func:`content_digest` walks an object (a block, with its plant, controller, model and functions) and hashes
what it holds:

* numbers, strings, ``None``: type and ``repr``;
* numpy arrays: dtype, shape and bytes, hashed on every call (an array changed in place changes the digest);
  object arrays element by element; ``scipy.sparse`` matrices by their coordinates;
* lists, tuples, dicts, sets: their items (a set order-free);
* functions: their identity, code (bytecode, constants, names; the one part cached, per code object, since a
  code object cannot change), closure cells' contents, defaults and keyword defaults; bound methods by
  function and instance; :func:`functools.partial` by function, arguments and keywords;
* an object whose class defines ``__digest_data__()``: what that method returns (an immutable, compact
  description of the object's content, for example :class:`~crident.signals.layout.Layout`'s lines as one
  text, 60 times faster than walking 3000 line objects);
* other objects: class and every attribute (``__dict__`` and ``__slots__``), skipping the attributes whose
  name contains ``cache`` or ``memo`` (derived data that building fills lazily, such as
  ``LineForm._cache`` or a plant's per-``T`` discretisation); a class may list further derived attributes in
  ``_digest_exclude``;
* what cannot be inspected (classes, modules, builtins, CasADi functions and expressions, locks):
  identity.  Such objects are immutable, or their change is not seen.

Objects met twice are hashed once (a back-reference), so cycles end.  What a function reads through its
globals is not part of its digest.  The digest is a key within one process (identities enter it), not a
stable file checksum.
"""

from __future__ import annotations

import functools
import hashlib
import re
import types
from typing import Any

import numpy as np

__all__ = ["content_digest"]

_SKIP = re.compile(r"cache|memo", re.IGNORECASE)
_SCALARS = (type(None), bool, int, float, complex, str)
_MAX_DEPTH = 200
_CODE_DIGESTS: dict[int, tuple[types.CodeType, bytes]] = {}


def content_digest(obj: Any) -> str:
    """A hex digest of what ``obj`` holds (see the module notes): equal while nothing in it changes.

    Parameters
    ----------
    obj : Any
        A block, or any object a block holds.

    Returns
    -------
    str
        32 hex characters (BLAKE2b, 16 bytes).
    """
    h = hashlib.blake2b(digest_size=16)
    _Walker(h).feed(obj, 0)
    return h.hexdigest()


def _code_digest(code: types.CodeType) -> bytes:
    """The digest of a code object (cached per object: code is immutable)."""
    hit = _CODE_DIGESTS.get(id(code))
    if hit is not None and hit[0] is code:
        return hit[1]
    h = hashlib.blake2b(digest_size=16)
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_freevars, code.co_cellvars)).encode())
    for c in code.co_consts:
        h.update(_code_digest(c) if isinstance(c, types.CodeType) else f"{type(c).__name__}:{c!r};".encode())
    out = h.digest()
    if len(_CODE_DIGESTS) > 4096:
        _CODE_DIGESTS.clear()
    _CODE_DIGESTS[id(code)] = (code, out)
    return out


class _Walker:
    def __init__(self, h: Any) -> None:
        self.h = h
        self.seen: dict[int, int] = {}
        self.keep: list[Any] = []  # holds what was walked, so that no id is reused during the walk

    def tag(self, text: str) -> None:
        self.h.update(text.encode())
        self.h.update(b";")

    def identity(self, obj: Any) -> None:
        t = type(obj)
        self.tag(f"id:{t.__module__}.{t.__qualname__}:{id(obj)}")

    def feed(self, obj: Any, depth: int) -> None:
        t = type(obj)
        if t in _SCALARS:
            self.tag(f"{t.__name__}:{obj!r}")
            return
        if t is bytes:
            self.tag(f"bytes:{len(obj)}")
            self.h.update(obj)
            return
        key = id(obj)
        if key in self.seen:
            self.tag(f"ref:{self.seen[key]}")
            return
        self.seen[key] = len(self.seen)
        self.keep.append(obj)
        if depth > _MAX_DEPTH:
            self.identity(obj)
            return
        d = depth + 1
        if isinstance(obj, np.ndarray):
            self.tag(f"nd:{obj.dtype.str}:{obj.shape}")
            if obj.dtype.hasobject:
                for x in obj.flat:
                    self.feed(x, d)
            else:
                self.h.update(np.ascontiguousarray(obj).view(np.uint8).reshape(-1).data)
        elif isinstance(obj, np.generic):
            self.tag(f"np:{obj.dtype.str}")
            self.h.update(obj.tobytes())
        elif isinstance(obj, list | tuple):
            self.tag(f"{t.__qualname__}:{len(obj)}")
            for x in obj:
                self.feed(x, d)
        elif isinstance(obj, dict):
            self.tag(f"{t.__qualname__}:{len(obj)}")
            for k, v in obj.items():
                self.feed(k, d)
                self.feed(v, d)
        elif isinstance(obj, set | frozenset):
            self.tag(f"{t.__qualname__}:{len(obj)}")
            for part in sorted(content_digest(x) for x in obj):
                self.tag(part)
        elif isinstance(obj, types.FunctionType):
            self.tag(f"fn:{obj.__module__}.{obj.__qualname__}:{id(obj)}")
            self.h.update(_code_digest(obj.__code__))
            for cell in obj.__closure__ or ():
                try:
                    self.feed(cell.cell_contents, d)
                except ValueError:  # an empty cell
                    self.tag("cell:empty")
            self.feed(obj.__defaults__, d)
            self.feed(obj.__kwdefaults__, d)
        elif isinstance(obj, types.MethodType):
            self.tag("method")
            self.feed(obj.__func__, d)
            self.feed(obj.__self__, d)
        elif isinstance(obj, functools.partial):
            self.tag("partial")
            self.feed(obj.func, d)
            self.feed(obj.args, d)
            self.feed(obj.keywords, d)
        elif isinstance(obj, type | types.ModuleType | types.BuiltinFunctionType | np.ufunc) or (
                t.__module__ or "").startswith(("casadi", "pyomo")):
            self.identity(obj)
        elif t.__module__.startswith("scipy.sparse") and hasattr(obj, "tocoo"):
            coo = obj.tocoo()
            self.tag(f"sparse:{obj.shape}")
            for a in (coo.row, coo.col, coo.data):
                self.feed(np.asarray(a), d)
        elif callable(getattr(t, "__digest_data__", None)):
            self.tag(f"data:{t.__module__}.{t.__qualname__}")
            self.feed(obj.__digest_data__(), d)
        else:
            self.attributes(obj, t, d)

    def attributes(self, obj: Any, t: type, depth: int) -> None:
        names: dict[str, None] = {}
        for klass in t.__mro__:
            slots = klass.__dict__.get("__slots__", ())
            for s in (slots,) if isinstance(slots, str) else slots:
                if s not in ("__dict__", "__weakref__"):
                    names[s] = None
        attrs = getattr(obj, "__dict__", None)
        if not isinstance(attrs, dict) and not names:
            self.identity(obj)
            return
        self.tag(f"obj:{t.__module__}.{t.__qualname__}:{id(t)}")
        exclude = set(getattr(t, "_digest_exclude", ()))
        items = list(attrs.items()) if isinstance(attrs, dict) else []
        items += [(s, getattr(obj, s)) for s in names if hasattr(obj, s)]
        for name, value in items:
            if name in exclude or _SKIP.search(name):
                continue
            self.tag(f"attr:{name}")
            self.feed(value, depth)
