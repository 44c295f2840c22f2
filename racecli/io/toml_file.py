"""`read_toml`: a TOML file the user named (pipeline, limits, calibration, robot config), its
failures as one line each."""

from __future__ import annotations

import tomllib
from pathlib import Path

from racecli.errors import FileFormatError
from racecli.io.text_file import read_text


def read_toml(path: str | Path, what: str) -> dict:
    """The TOML document at ``path``; ``what`` names the file in the errors (``"limits file"``)."""
    path = Path(path)
    text = read_text(path, what, "a TOML file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{what} {path} is not valid TOML: {exc}") from None
