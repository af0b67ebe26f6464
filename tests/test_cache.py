"""The per-model caches (spinekit.core.cache) live and die with their model."""

import copy
import gc
import os
import pickle
import weakref

import pytest

import spinekit
from spinekit.core import registry
from spinekit.core.cache import ATTRIBUTE, per_model
from spinekit.core.study import run_study

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NORIB = os.path.join(ROOT, "models", "xml", "thoracolumbar_noribcage.xml")
SMALL = os.path.join(ROOT, "models", "xml", "examples", "lumbar_small.xml")
STANDING = os.path.join(ROOT, "models", "tasks", "standing.xml")


def test_per_model_builds_once_per_model_and_key():
    a, b = spinekit.load_model(SMALL), spinekit.load_model(SMALL)
    calls = []
    assert per_model(a, "k", lambda: calls.append(1) or "x") == "x"
    assert per_model(a, "k", lambda: calls.append(1) or "y") == "x"
    assert per_model(b, "k", lambda: calls.append(1) or "z") == "z"  # an equal model is another object
    assert len(calls) == 2


@pytest.mark.parametrize("solver", ["rigid", "fdk"])
def test_a_model_and_its_scaled_copy_are_freed_after_a_study(solver, tmp_path):
    """The structures a study caches refer back to their model; the cache kept every model alive
    (a batch sweeping the subject's mass grew in every worker)."""
    model = spinekit.load_model(NORIB)
    path = tmp_path / "heavy.xml"
    path.write_text(open(STANDING).read().replace('mass="70" height="1.68"', 'mass="90" height="1.85"'))
    task = spinekit.load_task(path)
    shared = registry.solver(solver)  # one solver object for several studies, as a batch worker
    result = run_study(model, task, solver=shared, warn=False)
    assert result.model is not model  # scaled to the task's subject
    refs = [weakref.ref(model), weakref.ref(result.model)]
    assert ATTRIBUTE in model.__dict__ or ATTRIBUTE in result.model.__dict__
    del model, result
    gc.collect()
    assert [r() is None for r in refs] == [True, True]


def test_pickles_and_copies_leave_the_cache_behind():
    model = spinekit.load_model(SMALL)
    run_study(model, STANDING, solver="rigid", warn=False)
    assert model.__dict__[ATTRIBUTE]
    for other in (pickle.loads(pickle.dumps(model)), copy.deepcopy(model), copy.copy(model)):
        # only the record that the model was read from its file goes along (not "edited")
        assert other.__dict__.get(ATTRIBUTE) == {"checked": "file"} and other == model
        run_study(other, STANDING, solver="rigid", warn=False)  # builds its own
        assert other.__dict__[ATTRIBUTE] is not model.__dict__[ATTRIBUTE]
