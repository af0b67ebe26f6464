"""spinekit: musculoskeletal models of the trunk.

Public API (heavy dependencies are imported lazily)::

    import spinekit
    model = spinekit.load_model("models/xml/examples/fourbar.xml")
    task = spinekit.load_task("models/tasks/standing.xml")

Units are SI throughout (m, kg, s, N, N·m, rad); axes follow ISB (x anterior, y superior,
z right; gravity along −y).
"""

__version__ = "0.1.0"

__all__ = ["load_model", "load_task", "write_model", "SpinekitError", "SpinekitWarning", "__version__"]


def load_model(path):
    """Load and validate a model XML file; return an immutable :class:`spinekit.core.model.Model`.

    Raises :class:`spinekit.core.errors.SpinekitError` listing every problem found.
    """
    from spinekit.core.xmlio import load_model as _load

    return _load(path)


def write_model(model, path=None):
    """Serialise a Model to XML (SI units); write to ``path`` atomically or return the text."""
    from spinekit.core.xmlio import write_model as _write

    return _write(model, path)


def load_task(path):
    """Load and validate a task XML file; return an immutable :class:`spinekit.core.task.Task`."""
    from spinekit.core.task import load_task as _load

    return _load(path)


def __getattr__(name):
    if name in ("SpinekitError", "SpinekitWarning"):
        from spinekit.core import errors

        return getattr(errors, name)
    raise AttributeError(name)
