"""Immutable containers shared by the descriptions and results: a read-only mapping and read-only arrays.

Results travel between processes (the study runner's process pool, the case cache), so
they must pickle: :class:`FrozenMap` does, unlike :class:`types.MappingProxyType`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import DTypeLike

K = TypeVar("K")
V = TypeVar("V")


class FrozenMap(Mapping[K, V]):
    """An immutable, picklable mapping; hashable when its values are.

    It compares equal to any mapping with the same items (as ``dict`` does).  The rig's
    assumptions (``str -> str``), study tables and kind parameters, and the ``info`` of
    results use it.

    Parameters
    ----------
    data
        The items (copied; nested containers are not frozen, see :func:`freeze`).
    """

    __slots__ = ("_d",)

    def __init__(self, data: Mapping[K, V] | None = None) -> None:
        object.__setattr__(self, "_d", dict(data or {}))

    def __getitem__(self, key: K) -> V:
        return self._d[key]

    def __iter__(self) -> Iterator[K]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __contains__(self, key: object) -> bool:
        return key in self._d

    def __hash__(self) -> int:
        return hash(frozenset(self._d.items()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and self._d == dict(other.items())

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is immutable")

    def __reduce__(self) -> tuple[type, tuple[dict[K, V]]]:
        return type(self), (self._d,)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._d!r})"


def freeze(obj: Any) -> Any:
    """A deep read-only copy: mappings become :class:`FrozenMap`, lists tuples; other values are kept."""
    if isinstance(obj, Mapping):
        return FrozenMap({k: freeze(v) for k, v in obj.items()})
    if isinstance(obj, list):
        return tuple(freeze(v) for v in obj)
    return obj


def readonly(a: Any, dtype: DTypeLike = float) -> np.ndarray:
    """A read-only copy of ``a`` as an array of ``dtype`` (``None``: the dtype numpy infers)."""
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr
