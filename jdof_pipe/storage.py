"""Object-storage URLs (fsspec): which strings are URLs, the filesystem behind one, and where its local
mirror lives.

A cache root, a dataset ``root:`` and predict's inputs may be fsspec URLs (``s3://bucket/prefix``);
``file://`` URLs and plain paths are local paths. For ``s3://`` the endpoint and credentials come from
the standard AWS variables (``AWS_ENDPOINT_URL``, ``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``,
``AWS_DEFAULT_REGION``), as for the AWS CLI. The extra ``pip install jdof-pipe[s3]`` brings fsspec and
s3fs.

Work on a remote cache or dataset happens on a local mirror under ``$JDOF_MIRROR`` (default
``~/.cache/jdof-pipe``): ``<base>/cache/<sha16(url)>`` and ``<base>/datasets/<sha16(url)>``.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from jdof_pipe.errors import UserError


def is_url(value: str | os.PathLike[str] | None) -> bool:
    """True for a remote fsspec URL (``s3://...``, ``memory://...``); False for paths and ``file://``."""
    if value is None or isinstance(value, Path):
        return False
    text = str(value)
    return "://" in text and not text.startswith("file://")


def local_path(value: str) -> str:
    """A ``file://`` URL as its path; anything else unchanged."""
    return value[len("file://"):] if value.startswith("file://") else value


def normalise_url(url: str) -> str:
    """``s3://bucket/prefix/`` -> ``s3://bucket/prefix`` (one spelling per location)."""
    return url.rstrip("/")


def _storage_options(protocol: str) -> dict[str, Any]:
    if protocol in ("s3", "s3a"):
        # no listing cache: other machines commit parts meanwhile, and a listing must show them
        options: dict[str, Any] = {"use_listings_cache": False}
        endpoint = os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL")
        if endpoint:
            options["client_kwargs"] = {"endpoint_url": endpoint}
        return options
    return {}


def filesystem(url: str) -> tuple[Any, str]:
    """``(fsspec filesystem, path inside it)`` for ``url``; a UserError when the protocol's package
    is missing."""
    try:
        import fsspec
    except ImportError:
        raise UserError(f"{url}: object storage needs fsspec and s3fs (pip install 'jdof-pipe[s3]')") from None
    protocol = url.split("://", 1)[0]
    try:
        fs, path = fsspec.core.url_to_fs(url, **_storage_options(protocol))
    except ImportError as exc:
        raise UserError(f"{url}: {exc} (pip install 'jdof-pipe[s3]')") from None
    except ValueError as exc:
        raise UserError(f"{url}: not a storage URL fsspec knows ({exc})") from None
    return fs, path.rstrip("/")


def mirror_base() -> Path:
    """Where local mirrors of remote caches and datasets live (``$JDOF_MIRROR``)."""
    return Path(os.environ.get("JDOF_MIRROR") or Path.home() / ".cache" / "jdof-pipe").expanduser().resolve()


def url_digest(url: str) -> str:
    return hashlib.sha256(normalise_url(url).encode()).hexdigest()[:16]


def mirror_dir(kind: str, url: str) -> Path:
    """The local mirror folder of a remote ``kind`` (``cache`` or ``datasets``) at ``url``."""
    return mirror_base() / kind / url_digest(url)


REMOTE_FILE = ".remote.json"


def open_mirror(url: str) -> Path:
    """The local mirror folder of the cache at ``url``, created with its ``.remote.json`` (which is
    how every entry under it finds its store: :func:`jdof_pipe.cache.remote.remote_of`)."""
    from jdof_pipe.atomic import write_json

    mirror = mirror_dir("cache", url)
    mirror.mkdir(parents=True, exist_ok=True)
    record = mirror / REMOTE_FILE
    if not record.is_file():
        write_json(record, {"url": normalise_url(url)})
    return mirror


def store_errors() -> tuple[type[BaseException], ...]:
    """The exceptions a store's client raises for a failed request (connection, rights, throttling)."""
    errors: list[type[BaseException]] = [OSError, TimeoutError]
    try:
        from botocore.exceptions import BotoCoreError, ClientError

        errors += [BotoCoreError, ClientError]
    except ImportError:
        pass
    return tuple(errors)


def storage_error(url: str, exc: BaseException) -> UserError:
    """One line for a store that cannot be reached or refuses (endpoint down, no bucket, no rights)."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return UserError(f"{url}: object storage error: {text[:300]} (check AWS_ENDPOINT_URL and the credentials)")
