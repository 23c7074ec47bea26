"""Loading a results directory of ``revdmp experiment`` / ``revdmp sweep``
into numpy arrays and pandas DataFrames (pure Python, read-only).

Layout (experiments/revdmp/experiments/experiment.hpp, sweep.hpp):
config.toml, provenance.json, notes.txt, metrics/<kind>.csv,
metrics/summary.csv, trajectories/*.csv; a sweep: sweep.json, points/*.csv,
sweep.csv. Metric cells are "%.6g" numbers or "nan", "inf", "-inf", which
load as floats; other cells (model names, statuses) stay strings.
:mod:`revdmp.stats` summarises the columns (median, nearest-rank quantile,
mean), as analysis/make_tables.py does for the paper's tables.
"""

from __future__ import annotations

import json
import os
from typing import Dict, List, Optional

import numpy as np

try:
    import tomllib  # Python >= 3.11
except ImportError:  # pragma: no cover
    tomllib = None

__all__ = ["Results", "load_results", "parse_cell", "read_rows", "read_table", "table_arrays"]


def parse_cell(cell):
    """A CSV cell as a float if it is a number (nan and inf included), else
    the string as it is (None, a cell missing from a short row, stays None)."""
    if cell is None:
        return None
    try:
        return float(cell)
    except ValueError:
        return cell


def read_rows(path: str) -> List[dict]:
    """A CSV as a list of rows, each {column: cell}, every cell through
    :func:`parse_cell` (numbers as float, other cells as str)."""
    import csv

    with open(path, newline="") as f:
        return [{k: parse_cell(v) for k, v in r.items()} for r in csv.DictReader(f)]


def read_table(path: str):
    """A metric or trajectory CSV as a pandas DataFrame (numeric columns as
    float, parsed as float() parses them: the same doubles as read_rows)."""
    import pandas as pd

    return pd.read_csv(path, keep_default_na=True, na_values=["nan"], float_precision="round_trip")


def table_arrays(path: str) -> Dict[str, np.ndarray]:
    """A CSV as {column: numpy array}: float64 where every cell is a number
    (nan/inf included), else an array of str."""
    import csv

    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise ValueError(f"{path}: empty file")
    header, body = rows[0], rows[1:]
    out: Dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        col = [parse_cell(r[j]) if j < len(r) else "" for r in body]
        if all(isinstance(c, float) for c in col):
            out[name] = np.array(col, dtype=float)
        else:
            out[name] = np.array([r[j] if j < len(r) else "" for r in body], dtype=str)
    return out


class Results:
    """A results directory, loaded lazily.

    Attributes
    ----------
    path : the directory
    config : dict (config.toml parsed)
    provenance : dict (provenance.json)
    notes : list of str (notes.txt)
    metrics : {kind: DataFrame} (metrics/*.csv except summary.csv)
    summary : DataFrame (metrics/summary.csv) or None
    trajectories : {name: DataFrame} (trajectories/*.csv)
    sweep : DataFrame (sweep.csv of a finished sweep) or None
    points : {point id: DataFrame} (points/*.csv of a sweep)
    """

    def __init__(self, path: str):
        if not os.path.isdir(path):
            raise FileNotFoundError(f"{path}: no such results directory")
        self.path = path
        self._cache: dict = {}

    def _file(self, *parts: str) -> str:
        return os.path.join(self.path, *parts)

    def _tables(self, sub: str, skip=()) -> Dict[str, "object"]:
        d = self._file(sub)
        if not os.path.isdir(d):
            return {}
        return {f[:-4]: read_table(os.path.join(d, f)) for f in sorted(os.listdir(d))
                if f.endswith(".csv") and f not in skip}

    @property
    def config(self) -> dict:
        p = self._file("config.toml")
        if "config" not in self._cache:
            if not os.path.exists(p) or tomllib is None:
                self._cache["config"] = {}
            else:
                with open(p, "rb") as f:
                    self._cache["config"] = tomllib.load(f)
        return self._cache["config"]

    @property
    def provenance(self) -> dict:
        p = self._file("provenance.json")
        if not os.path.exists(p):
            return {}
        with open(p) as f:
            return json.load(f)

    @property
    def notes(self) -> List[str]:
        p = self._file("notes.txt")
        if not os.path.exists(p):
            return []
        with open(p) as f:
            return [line.rstrip("\n") for line in f if line.strip()]

    @property
    def metrics(self) -> dict:
        if "metrics" not in self._cache:
            self._cache["metrics"] = self._tables("metrics", skip=("summary.csv",))
        return self._cache["metrics"]

    @property
    def summary(self):
        p = self._file("metrics", "summary.csv")
        return read_table(p) if os.path.exists(p) else None

    @property
    def trajectories(self) -> dict:
        if "trajectories" not in self._cache:
            self._cache["trajectories"] = self._tables("trajectories")
        return self._cache["trajectories"]

    @property
    def sweep(self):
        p = self._file("sweep.csv")
        return read_table(p) if os.path.exists(p) else None

    @property
    def points(self) -> dict:
        return self._tables("points")

    def rows(self, kind: str) -> List[dict]:
        """metrics/<kind>.csv (or "summary", "sweep") as a list of rows
        {column: float or str} (:func:`read_rows`)."""
        return read_rows(self._table_path(kind))

    def has(self, kind: str) -> bool:
        """Whether metrics/<kind>.csv (or "summary", "sweep": sweep.csv) exists."""
        return os.path.exists(self._table_path(kind))

    def _table_path(self, kind: str) -> str:
        return self._file("sweep.csv") if kind == "sweep" else self._file("metrics", kind + ".csv")

    def arrays(self, kind: str) -> Dict[str, np.ndarray]:
        """metrics/<kind>.csv (or "summary", "sweep") as {column: numpy array}."""
        return table_arrays(self._table_path(kind))

    def __repr__(self) -> str:
        kinds = ", ".join(self.metrics) or "none"
        return f"Results({self.path!r}: metrics {kinds})"


def load_results(path: str) -> Results:
    """Loads a results directory of an experiment or a sweep (see :class:`Results`)."""
    return Results(path)
