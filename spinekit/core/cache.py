"""Per-model caches: compiled structures (kinematic systems, path sets, elastic sets …) are
built once per model and kept while the model object is alive. Models are immutable, so the
object is a sound key. The cache lives on the model object itself: the structures refer back
to their model, and a reference cycle is freed with the model by the garbage collector (a
module-level table, even of weak references, kept every model alive through its structures).
`Model.__getstate__` leaves the cache out of a pickle or a copy."""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TypeVar

T = TypeVar("T")
#: the attribute of a model object that holds its cache
ATTRIBUTE = "_spinekit_cache"
#: the cache key that records how a model was checked: "file" (`xmlio.load_model`) or "python"
#: (`checks.checked_model`); the one entry a pickle or copy keeps (`Model.__getstate__`)
CHECKED = "checked"


def per_model(model, key: Hashable, build: Callable[[], T]) -> T:
    """The object ``build()`` returned for (model, key), built on first use."""
    store = model.__dict__.get(ATTRIBUTE)
    if store is None:
        store = model.__dict__[ATTRIBUTE] = {}  # a frozen dataclass: not through setattr
    try:
        return store[key]
    except KeyError:
        obj = store[key] = build()
        return obj
