"""The version a mean-field result carries (attrs `version`): the installed project's."""

from __future__ import annotations

from importlib import metadata


def version() -> str:
    try:
        return metadata.version("aggfrag-compare")
    except metadata.PackageNotFoundError:  # pragma: no cover - source tree without install
        return "0+unknown"
