"""The labelled result of a sweep: an ``xarray.Dataset``, saved to and loaded from NetCDF.

One variable per output, with named dimensions (the case axes first: the
grid's parameters, or ``case`` for a list; then ``time``, ``node``, ``mode``,
...), coordinates and ``units`` attributes; the dataset's attributes hold the
inputs (JSON: the base parameters, the cases, the options) and the versions
of tether_jax, jax and diffrax.

File format: NetCDF-4 (HDF5) through ``h5netcdf``. Chosen over NetCDF-3
(xarray's SciPy engine) because NetCDF-3 has no variable-length strings (the
per-case status and reason), no 64-bit integers and no compression, and over
Zarr because one sweep is one file that ``ncdump`` and every NetCDF reader
open, and nothing here needs Zarr's chunked cloud or parallel writes (the
processes of a multi-host sweep gather their cases, and process 0 writes).
"""

from __future__ import annotations

import json
import os

import numpy as np

__all__ = ["FORMAT", "Labelled", "check_writable", "load_sweep", "params_json", "save_sweep"]

FORMAT = "tether_jax sweep/1"
ENGINE = "h5netcdf"


def params_json(params) -> dict:
    """The base tether parameters as plain JSON values."""
    out = {
        name: float(np.asarray(getattr(params, name)))
        for name in ("design_stress", "youngs_modulus", "density", "anchor_area", "length", "damping_time")
    }
    out["n_segments"] = int(params.n_segments)
    out["j2"] = None if params.earth.j2 is None else float(params.earth.j2)
    out["tides"] = None if params.tides is None else params.tides.metadata()
    return out


class Labelled:
    """Builds a Dataset from flat per-case arrays (the case axis first), reshaped onto the case dims."""

    def __init__(self, spec):
        self.spec = spec
        self.dims = tuple(spec.dims)
        self.shape = tuple(spec.shape)
        self.variables: dict = {}
        self.coords: dict = {}
        units = _case_units(spec)
        for name, (dims, values) in spec.coords.items():
            self.coords[name] = (dims, np.asarray(values), units.get(name, {}))

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def coord(self, name, values, units: str | None = None, long_name: str | None = None, dims=None):
        attrs = {k: v for k, v in (("units", units), ("long_name", long_name)) if v is not None}
        self.coords[name] = ((name,) if dims is None else tuple(dims), np.asarray(values), attrs)

    def add(self, name, values, extra_dims=(), units: str | None = None, long_name: str | None = None):
        """Variable ``name`` from (B, *extra) values: dims = the case dims + ``extra_dims``."""
        values = np.asarray(values)
        if values.dtype.kind in "US":
            values = values.astype(object)
        extra = values.shape[1:]
        if len(extra) != len(extra_dims) or values.shape[0] != self.size:
            raise ValueError(
                f"variable {name}: shape {values.shape} does not fit {self.size} cases x {extra_dims}"
            )
        attrs = {k: v for k, v in (("units", units), ("long_name", long_name)) if v is not None}
        self.variables[name] = (self.dims + tuple(extra_dims), values.reshape(self.shape + extra), attrs)

    def build(self, attrs: dict):
        import xarray as xr

        ds = xr.Dataset(
            {k: xr.Variable(d, v, a) for k, (d, v, a) in self.variables.items()},
            coords={k: xr.Variable(d, v, a) for k, (d, v, a) in self.coords.items()},
        )
        ds.attrs.update(_attrs(attrs))
        return ds


def _case_units(spec) -> dict:
    from .cases import PARAMETERS

    out = {name: {"units": p.units, "long_name": p.long_name} for name, p in PARAMETERS.items()}
    out["case"] = {"long_name": "case index"}
    return out


def _attrs(extra: dict) -> dict:
    import diffrax
    import jax

    from .._base.version import __version__

    attrs = {
        "format": FORMAT,
        "tether_jax_version": __version__,
        "jax_version": jax.__version__,
        "diffrax_version": diffrax.__version__,
    }
    for key, value in extra.items():
        attrs[key] = (
            json.dumps(value, sort_keys=True, default=float) if isinstance(value, (dict, list)) else value
        )
    return attrs


class MissingDependencyError(ImportError):
    """A package the requested output needs is not installed (the message says which, and how)."""


def check_writable(path) -> None:
    """Raise now if :func:`save_sweep` could not write ``path``: call it before computing a sweep.

    Checks that the NetCDF engine imports (``h5netcdf`` and its HDF5 backend
    ``h5py``, an extra of h5netcdf since 1.9) and that a file can be created in
    the folder of ``path`` (the folder must exist; nothing is left behind).

    Raises:
        MissingDependencyError: h5netcdf or h5py is not installed (an ImportError).
        OSError: the folder of ``path`` is missing or not writable (the folder named).
    """
    import tempfile

    for module in ("h5netcdf", "h5py"):
        try:
            __import__(module)
        except ImportError as err:
            raise MissingDependencyError(
                f"writing a sweep (NetCDF-4 through h5netcdf) needs {module}, which does not import "
                f"({err}): install it with  python3 -m pip install 'h5netcdf[h5py]'"
            ) from None
    folder = os.path.dirname(os.path.abspath(os.fspath(path)))
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe-", suffix=".nc")
    except OSError as err:
        raise OSError(err.errno, err.strerror, folder) from None
    os.close(fd)
    os.remove(probe)


def save_sweep(ds, path) -> None:
    """Write the dataset to a NetCDF-4 file (h5netcdf), atomically; :func:`load_sweep` reads it back.

    Raises (before writing anything) the errors of :func:`check_writable`.
    """
    from ..integrate.checkpoints import atomic_write

    check_writable(path)
    encoding = {
        name: {"compression": "gzip", "compression_opts": 4}
        for name, var in ds.data_vars.items()
        if var.dtype.kind == "f" and var.size > 1024
    }

    def write(tmp):
        ds.to_netcdf(tmp, engine=ENGINE, encoding=encoding)

    atomic_write(os.fspath(path), write)


def load_sweep(path):
    """Read a sweep written by :func:`save_sweep` (loaded into memory; the file is closed)."""
    import xarray as xr

    ds = xr.load_dataset(os.fspath(path), engine=ENGINE)
    if ds.attrs.get("format") != FORMAT:
        raise ValueError(
            f"{os.fspath(path)!r} is not a tether_jax sweep (format {ds.attrs.get('format')!r}, "
            f"expected {FORMAT!r})"
        )
    return ds
