"""The model cache: the fitted models of a release's surrogates, kept on disk in a safe format.

Fitting a surrogate (:class:`designkit.surrogate.Surrogate`: the classifier, the two regressors and their 20
bootstrap refits) takes seconds and needs scikit-learn, whose import alone is about 1.5 s of a cold start on two
cores. The fits are a few arrays (:mod:`designkit.fitted`), so :meth:`Surrogate.from_release` keeps them in
:func:`model_cache_dir` (``$XDG_CACHE_HOME/slitdam/designkit/models``, ``~/.cache`` without XDG_CACHE_HOME), one
NumPy ``.npz`` file per :func:`model_cache_key`; a later load reads the arrays back (milliseconds, no
scikit-learn) and predicts exactly as the refit would.

Nothing in an entry is executed or unpickled: it holds a JSON header and numeric and text arrays only, read
with ``allow_pickle=False``. The fits' arrays (about 900 of them, 1.7 MB for v0) are stored end to end in one
array per dtype, the header saying where each lies (its offset, shape and memory order, kept so that the
linear algebra sees the arrays as the fit left them); an archive of a few members reads in milliseconds where
one of 1200 took half a second. The bootstrap refits are kept over the table's design points
(:mod:`designkit.points`), p² numbers a process instead of an n × n Cholesky factor: for a table of v1's initial
design (588 runs at 196 points) an entry of 42 MB instead of 352 MB. The key is the sha256 of everything the fits
are computed from: the training table's design coordinates and outcomes (its content and order, whichever store it
came from), the model families and link, the bootstrap's size and seed, :data:`MODEL_FORMAT` (the version of the
fitting and of the entry's layout, raised whenever either changes), designkit's model code, the versions of numpy,
scipy and scikit-learn, and the BLAS libraries and the processor kernels they chose (a fit on another processor may
differ in its last bits). An entry is used only when its header names this key and format, its sha256 matches
its content, and every array the fits need is there with its dtype, shape and finite values in range
(:func:`designkit.fitted.fits_from_arrays`); otherwise the models are refitted and the entry rewritten, with a
:class:`ModelCacheWarning` naming the file. The cache holds surrogates of every family in any mix, each model in its
fitted form: the Gaussian processes (the defaults; :mod:`designkit.fitted`), the logistic classifier and the
Bayesian polynomial regressor (:mod:`designkit.fitted_linear`), the random forests (:mod:`designkit.fitted_forest`;
their nodes make the largest entries: some 40 bytes a node, about 70 nodes a tree on 147 runs and 290 on 588, so
a forest regressor with its 20 refits is about 48 MB of a release of v1's size).

The interval calibration has its own cache (:mod:`designkit.surrogate`), read at each load.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import uuid
import warnings
import zipfile
from pathlib import Path

import numpy as np

from .common import FEATURES, blas_controller
from .fitted import SurrogateFits, fits_from_arrays, fits_to_arrays

__all__ = ["MODEL_FORMAT", "ModelCacheWarning", "model_cache_dir", "model_cache_key", "read_fits", "write_fits",
           "library_versions"]

# 2: the bootstrap refits kept over the design points (designkit.points); 3: the layout names the family of each
# full fit and of each refit not kept over the design points, and the logistic and Bayesian polynomial families are
# kept too (designkit.fitted_linear); 4: the random forests are kept too (designkit.fitted_forest)
MODEL_FORMAT = 4
_HEADER = "header"
# the files whose code the fits and their layout depend on (the table's content is hashed itself)
_CODE = ("common.py", "data.py", "fitted.py", "fitted_forest.py", "fitted_linear.py", "model_cache.py", "models.py",
         "points.py", "surrogate.py")


class ModelCacheWarning(UserWarning):
    """A model cache entry failed its check and is refitted."""


def model_cache_dir() -> Path:
    """Folder of the model cache, ``$XDG_CACHE_HOME/slitdam/designkit/models`` (``~/.cache`` without
    XDG_CACHE_HOME), read from the environment at each call."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "slitdam" / "designkit" / "models"


def library_versions() -> dict:
    """The versions of numpy, scipy and scikit-learn, without importing scikit-learn (from its installed
    metadata)."""
    from importlib.metadata import version

    import scipy

    return {"numpy": np.__version__, "scipy": scipy.__version__, "sklearn": version("scikit-learn")}


def _blas() -> list[str]:
    return sorted(f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                  for i in blas_controller().info() if i.get("user_api") == "blas")


def model_cache_key(table, classifier_family: str, regressor_family, *, link: str, n_bootstrap: int,
                    bootstrap_seed: int) -> str:
    """sha256 (hex) of everything the fits of a surrogate are computed from (module docstring);
    ``regressor_family``: one family name, or a mapping of E_m and E_K to theirs."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(f"designkit models {MODEL_FORMAT}\n".encode())
    digest.update(table[list(FEATURES) + ["mechanism", "E_m", "E_K"]].to_csv(index=False).encode())
    digest.update(json.dumps({"classifier": classifier_family, "regressor": regressor_family, "link": link,
                              "bootstrap": [int(n_bootstrap), int(bootstrap_seed)], "versions": library_versions(),
                              "machine": platform.machine(), "blas": _blas()}, sort_keys=True).encode())
    for name in _CODE:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()


def _pack(arrays: dict) -> tuple[dict, dict]:
    """(index, blobs): the arrays end to end in one blob per dtype; index[name] = [blob, offset, shape, order]."""
    parts: dict = {}
    index = {}
    for name in sorted(arrays):
        a = np.asarray(arrays[name])
        order = "F" if a.ndim > 1 and a.flags.f_contiguous and not a.flags.c_contiguous else "C"
        blob = f"blob_{a.dtype.kind}{a.dtype.itemsize}"
        chunks = parts.setdefault(blob, [])
        index[name] = [blob, sum(c.size for c in chunks), list(a.shape), order]
        chunks.append(a.ravel(order=order))
    return index, {blob: np.concatenate(chunks) for blob, chunks in parts.items()}


def _unpack(index, blobs: dict) -> dict:
    """The arrays of :func:`_pack`'s index (views into the blobs); ValueError for an index that does not fit."""
    if not isinstance(index, dict):
        raise ValueError("its index of arrays is not a JSON object")
    arrays = {}
    for name, where in index.items():
        try:
            blob, offset, shape, order = where
            data = blobs[blob]
            if data.ndim != 1:
                raise ValueError
            size = int(np.prod(shape, dtype=np.int64))
            if not (isinstance(offset, int) and 0 <= offset and offset + size <= data.size and order in "CF"):
                raise ValueError
            arrays[name] = data[offset:offset + size].reshape(shape, order=order)
        except (ValueError, TypeError, KeyError):
            raise ValueError(f"its index places array {name!r} outside its blobs") from None
    return arrays


def _checksum(header: dict, arrays: dict) -> str:
    """sha256 of the header (without its checksum) and of every array's name, dtype, shape and bytes."""
    digest = hashlib.sha256(json.dumps({k: v for k, v in header.items() if k != "sha256"}, sort_keys=True).encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"\n{name} {a.dtype.str} {a.shape}\n".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def write_fits(key: str, fits: SurrogateFits) -> None:
    """Write ``fits`` as the entry of ``key``, atomically (a temporary file renamed into place). A cache only: a
    folder that cannot be written costs the next load the fits, nothing else."""
    layout, arrays = fits_to_arrays(fits)
    index, blobs = _pack(arrays)
    header = {"format": MODEL_FORMAT, "key": key, "layout": layout, "index": index}
    header["sha256"] = _checksum(header, blobs)
    path = model_cache_dir() / f"{key}.npz"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
        with open(partial, "wb") as f:
            np.savez(f, **{_HEADER: np.array(json.dumps(header))}, **blobs)
        os.replace(partial, path)
    except OSError:
        pass


def _problem_of_entry(header, arrays: dict, key: str) -> str | None:
    if not isinstance(header, dict):
        return "its header is not a JSON object"
    if header.get("format") != MODEL_FORMAT:
        return f"its format is {header.get('format')!r}, not {MODEL_FORMAT}"
    if header.get("key") != key:
        return "it was written for other inputs"
    if header.get("sha256") != _checksum(header, arrays):
        return "its checksum does not match its content"
    return None


def read_fits(key: str, n_runs: int, n_refits: int, *, n_points: int) -> SurrogateFits | None:
    """The cached fits for ``key`` (a training table of ``n_runs`` runs at ``n_points`` distinct design points,
    ``n_refits`` bootstrap refits), or None
    when there is no entry or the entry fails its check (then with a :class:`ModelCacheWarning` naming the file;
    the caller refits and rewrites it)."""
    path = model_cache_dir() / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            blobs = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, AttributeError, TypeError) as exc:
        # not an .npz archive (np.load of an .npy file gives an array, which has no .files), truncated,
        # an array that needs unpickling, a member that fails its CRC
        problem = f"it cannot be read as arrays ({type(exc).__name__}: {exc})"
    else:
        header_array = blobs.pop(_HEADER, None)
        problem, fits = None, None
        try:
            if header_array is None or header_array.dtype.kind != "U" or header_array.ndim != 0:
                raise ValueError("it has no header")
            header = json.loads(str(header_array))
            problem = _problem_of_entry(header, blobs, key)
            if problem is None:
                fits = fits_from_arrays(header["layout"], _unpack(header.get("index"), blobs), n_runs,
                                        n_refits, n_points=n_points)
        except ValueError as exc:  # not JSON, or arrays that do not make the fits
            problem = str(exc)
        if problem is None:
            return fits
    warnings.warn(f"model cache {path} failed its check: {problem}; refitting the models and rewriting the file",
                  ModelCacheWarning, stacklevel=3)
    return None
