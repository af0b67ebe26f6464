"""Parameter tables of the shipped models (``spinekit/data/<model>/*.csv``) with source checks.

Every number a builder takes goes through `Table.num`, which refuses a value whose row has no
source text for it (the column that documents it is named in `SOURCE_COLUMNS`). So a table row
without a source cannot silently enter a generated model.
"""

from __future__ import annotations

import csv
import io
import math
from functools import lru_cache
from importlib import resources

#: table -> {value column (or prefix) -> column holding its source text}. A prefix ends in "*".
SOURCE_COLUMNS: dict[str, dict[str, str]] = {
    "vertebrae": {"body_height_*": "body_height_source", "endplate_*": "endplate_source",
                  "centre_*": "centre_source", "body_angle_deg": "centre_source",
                  "spinous_tip_*": "process_source", "tp_tip_*": "process_source"},
    "discs": {"disc_height_mm": "disc_height_source", "disc_area_mm2": "disc_area_source",
              "idp_factor": "idp_factor_source", "k_flex_*": "k_rot_source", "k_ext_*": "k_rot_source",
              "k_latbend_*": "k_rot_source", "k_axrot_*": "k_rot_source",
              "k_comp_*": "k_comp_source", "k_shear_*": "k_shear_source",
              "noribcage_factor_*": "noribcage_source", "disc_lordosis_deg": "disc_lordosis_source",
              "rest_flexion_deg": "rest_flexion_source"},
    "masses": {"mass_kg": "mass_source", "mass_fraction": "mass_source",
               "reference_body_mass_kg": "mass_source", "com_*": "com_note"},
    "ribs": {"rib_length_mm": "rib_length_source", "head_local_*": "head_local_note",
             "tubercle_local_*": "tubercle_local_note", "p_*": "shape_note",
             "inclination_deg": "inclination_note", "cartilage_length_mm": "cartilage_note"},
    "sternum": {"x_m": "description_source", "y_m": "description_source", "z_m": "description_source",
                "segment_length_mm": "description_source"},
    "muscles": {"origin_*": "attachment_source", "insertion_*": "attachment_source",
                "pcsa_cm2": "pcsa_source"},
    "rhythm": {"share_*": "source", "alt_*": "alt_source"},
    "ribcage_stiffness": {"stiffness_value": "source"},
    "specific_tension": {"specific_tension_n_per_cm2": "source"},
    "model_choices": {"value": "source"},
}

#: columns that hold numbers but are not values: indices and units
NOT_VALUES = {"ribs": {"rib_number"}, "model_choices": {"unit"}}

#: the key column of each table (rows are looked up by it)
KEYS = {"vertebrae": "level", "discs": "joint", "masses": "segment", "ribs": "rib",
        "sternum": "landmark", "muscles": "name", "ribcage_stiffness": None, "rhythm": None,
        "specific_tension": "group", "model_choices": "name"}


class TableError(ValueError):
    """A table is missing a row or column, a value is not a number, or has no source."""


class Table:
    """Rows of one CSV table (dicts of strings, file order) with typed, source-checked access."""

    def __init__(self, name: str, rows: list[dict[str, str]]):
        self.name = name
        self.rows = rows
        key = KEYS.get(name)
        self.by_key = {r[key]: r for r in rows} if key else {}
        self._sources = SOURCE_COLUMNS.get(name, {})

    def __iter__(self):
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)

    def row(self, key: str) -> dict[str, str]:
        try:
            return self.by_key[key]
        except KeyError:
            raise TableError(f"{self.name}.csv has no row '{key}'") from None

    def source_column(self, column: str) -> str:
        if column in self._sources:
            return self._sources[column]
        for pat, src in self._sources.items():
            if pat.endswith("*") and column.startswith(pat[:-1]):
                return src
        raise TableError(f"{self.name}.csv: column '{column}' has no documented source column")

    def source(self, row: dict[str, str], column: str) -> str:
        """The source text that documents ``row[column]``."""
        return row.get(self.source_column(column), "").strip()

    def num(self, row: dict[str, str] | str, column: str) -> float:
        """``row[column]`` as a float; refuses empty values and values without source text."""
        if isinstance(row, str):
            row = self.row(row)
        text = row.get(column)
        if text is None:
            raise TableError(f"{self.name}.csv has no column '{column}'")
        text = text.strip()
        if not text:
            raise TableError(f"{self.name}.csv row {_label(row)}: '{column}' is empty")
        try:
            value = float(text)
        except ValueError:
            raise TableError(f"{self.name}.csv row {_label(row)}: '{column}' = {text!r} is not a number") from None
        if not math.isfinite(value):
            raise TableError(f"{self.name}.csv row {_label(row)}: '{column}' is not finite")
        if not self.source(row, column):
            raise TableError(f"{self.name}.csv row {_label(row)}: '{column}' has no source "
                             f"(column '{self.source_column(column)}' is empty)")
        return value

    def vec(self, row, prefix: str) -> tuple[float, float, float]:
        """(x, y, z) from the columns ``<prefix>_x_m``, ``_y_m``, ``_z_m``."""
        return tuple(self.num(row, f"{prefix}_{c}_m") for c in "xyz")

    def has(self, row: dict[str, str], column: str) -> bool:
        return bool(row.get(column, "").strip())


def _label(row: dict[str, str]) -> str:
    first = next(iter(row.values()), "")
    return repr(first)


@lru_cache(maxsize=None)
def _read(model: str, name: str) -> tuple[tuple[tuple[str, str], ...], ...]:
    text = resources.files("spinekit").joinpath(f"data/{model}/{name}.csv").read_text(encoding="utf-8")
    return tuple(tuple(r.items()) for r in csv.DictReader(io.StringIO(text)))


def load_table(model: str, name: str) -> Table:
    """Table ``name`` of the shipped model ``model`` (e.g. "thoracolumbar", "ribs")."""
    return Table(name, [dict(r) for r in _read(model, name)])


class Tables:
    """All tables of one shipped model, loaded lazily by attribute: ``Tables("thoracolumbar").ribs``."""

    def __init__(self, model: str = "thoracolumbar"):
        self.model = model
        self._cache: dict[str, Table] = {}

    def __getattr__(self, name: str) -> Table:
        if name.startswith("_"):
            raise AttributeError(name)
        if name not in self._cache:
            self._cache[name] = load_table(self.model, name)
        return self._cache[name]

    def choice(self, name: str) -> float:
        """A modelling choice from model_choices.csv (value in the unit the row states)."""
        return self.model_choices.num(name, "value")
