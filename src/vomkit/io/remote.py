"""Scans named by URL (``s3://``, ``gs://``, ``https://``, ``file://``, any fsspec protocol).

A URL is fetched through fsspec (the file-system layer Dask reads with) into vomkit's cache
folder, once per version of the remote file, and then read as a local file; ``file://`` URLs
are read in place. A header (NRRD, MetaImage) brings the data files it names, which must be
plain file names beside it: the header is parsed by the reader's own parser, every data-file
field (each spelling, ``LIST`` and name formats) is checked before anything is downloaded,
and the reader checks each file again as it opens it (:func:`reading`,
:mod:`._datafiles`), so that a served header cannot make vomkit read a local file. A folder
URL (a DICOM series, a folder of masks) brings its files. Protocols beyond the local and HTTP
ones need their fsspec driver (``s3fs``, ``gcsfs``, ``adlfs``, ...), with the credentials
those drivers read from the environment.
"""

from __future__ import annotations

import os
import posixpath
import re
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..cache import cache_subdir, source_digest
from ..errors import LoadError
from ._datafiles import confined, refuse_unless_beside

INSTALL_HINT = 'pip install "vomkit[remote]"'
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
# Keys of ``fs.info`` that change when the remote file changes, in the drivers' spellings.
_VERSION_KEYS = ("ETag", "etag", "md5Hash", "generation", "version_id", "mtime", "LastModified")


def is_url(path: object) -> bool:
    """Whether ``path`` is a URL (``scheme://...``) rather than a local path."""
    return isinstance(path, str) and bool(_SCHEME.match(path))


def _filesystem(url: str):
    try:
        import fsspec
    except ImportError:
        raise LoadError(url, f"reading a URL needs fsspec: {INSTALL_HINT}") from None
    try:
        return fsspec.core.url_to_fs(url)
    except ImportError as e:  # the protocol's driver is missing (fsspec names it)
        raise LoadError(url, " ".join(str(e).split())) from None
    except ValueError as e:  # an unknown protocol
        raise LoadError(url, " ".join(str(e).split()) or "not a URL fsspec can open") from None


def _is_local(fs) -> bool:
    return "file" in (fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,))


def _info(url: str, fs, path: str) -> dict:
    try:
        return fs.info(path)
    except FileNotFoundError:
        raise LoadError(url, "no such file or folder") from None
    except Exception as e:  # a driver's own errors (network, permission): one line
        raise LoadError(url, f"cannot reach it ({e.__class__.__name__}: {e})") from None


def _version(info: dict) -> str:
    size = info.get("size") or 0
    tag = next((str(info[k]) for k in _VERSION_KEYS if info.get(k) is not None), "")
    return f"{size}:{tag}"


def glob(pattern: str) -> list[str]:
    """The URLs that match ``pattern`` (``s3://bucket/cases/*.nii.gz``), sorted."""
    fs, path = _filesystem(pattern)
    try:
        found = fs.glob(path)
    except Exception as e:
        raise LoadError(pattern, f"cannot list it ({e.__class__.__name__}: {e})") from None
    return sorted(fs.unstrip_protocol(p) for p in found)


def stamp(url: str) -> str:
    """``size:version`` of the file (a folder: of each of its files), ``missing`` when it is
    not there; what ``--resume`` compares, as a local file's size and mtime."""
    fs, path = _filesystem(url)
    try:
        info = fs.info(path)
        if info.get("type") == "directory":
            found = fs.find(path, detail=True)
            return source_digest(*(f"{k}={_version(v)}" for k, v in sorted(found.items())))
    except FileNotFoundError:
        return "missing"
    except Exception:  # unreachable now: a stamp that matches nothing recorded
        return "?"
    return _version(info)


def data_file_names(header: Path) -> list[str]:
    """The data files a fetched header names, parsed as its reader parses it (NRRD and
    MetaImage; other formats name none)."""
    name = header.name.lower()
    if name.endswith((".nhdr", ".nrrd")):
        from .nrrd_format import data_files, read_header

        with open(header, "rb") as fh:
            return data_files(header, read_header(header, fh)[0]) or []
    if name.endswith((".mhd", ".mha")):
        from .metaimage import read_header as read_meta_header

        return read_meta_header(header).data_files or []
    return []


def _companions(url: str, header: Path, path: str) -> list[tuple[str, str]]:
    """``(remote path, local name)`` of the data files a fetched header names, each of them
    a plain file name beside the header (else a LoadError naming ``url``). NRRD data in
    several files are checked but not fetched: the reader refuses them."""
    try:
        names = data_file_names(header)
    except LoadError as e:
        raise LoadError(url, e.problem.replace(str(header), url)) from None
    except OSError as e:
        raise LoadError(url, f"cannot read the header ({e.strerror or e})") from None
    for name in names:
        refuse_unless_beside(url, name)
    if len(names) > 1 and not header.name.lower().endswith((".mhd", ".mha")):
        return []
    folder = posixpath.dirname(path)
    return [(posixpath.join(folder, name), name) for name in dict.fromkeys(names)]


def fetch(url: str) -> Path:
    """The local copy of ``url`` (a file or a folder): downloaded whole into the cache
    folder once per remote version, or the file itself for a ``file://`` URL.

    Raises:
        LoadError: fsspec or the protocol's driver is missing, the URL names nothing, or it
            cannot be reached; the message names the URL.
    """
    fs, path = _filesystem(url)
    info = _info(url, fs, path)
    if _is_local(fs):
        return Path(path)
    name = posixpath.basename(path.rstrip("/")) or "scan"
    key = source_digest(url, _version(info) if info.get("type") != "directory" else stamp(url))
    root = cache_subdir("remote")
    final = root / key
    if (final / name).exists():
        return final / name
    part = Path(tempfile.mkdtemp(prefix=f".{key}-", dir=root))
    try:
        if info.get("type") == "directory":
            fs.get(path.rstrip("/") + "/", str(part / name) + "/", recursive=True)
        else:
            fs.get_file(path, str(part / name))
            for remote, local in _companions(url, part / name, path):
                if local != name:
                    fs.get_file(remote, str(part / local))
        try:
            os.replace(part, final)  # whole, or not at all
        except OSError:  # another process put the same version there first
            if not (final / name).exists():
                raise
    except LoadError:
        raise
    except FileNotFoundError as e:
        raise LoadError(url, f"a file it needs is missing ({e.filename or e})") from None
    except Exception as e:
        raise LoadError(url, f"cannot download it ({e.__class__.__name__}: {e})") from None
    finally:
        shutil.rmtree(part, ignore_errors=True)
    return final / name


@contextmanager
def reading(url: str, local: Path) -> Iterator[None]:
    """Reading ``local``, the copy of ``url``: errors name the URL (:func:`named_as`), and
    unless the URL is a local one (``file://``), the headers in the copy may name only the
    data files beside them (:func:`._datafiles.confined`)."""
    with named_as(url, local):
        if _is_local(_filesystem(url)[0]):
            yield
            return
        with confined(local if local.is_dir() else local.parent):
            yield


@contextmanager
def named_as(url: str, local: Path) -> Iterator[None]:
    """Errors of reading ``local``, the fetched copy, name ``url``, not the cache's file."""
    try:
        yield
    except LoadError as e:
        if e.path == url:
            raise
        raise LoadError(url, e.problem.replace(str(local), url)) from None
