"""`read_toml`: a TOML file the user named (pipeline, limits, calibration, robot config), its
failures as one line each."""

from __future__ import annotations

import tomllib
from pathlib import Path

from racecli.errors import FileFormatError, InputError


def read_toml(path: str | Path, what: str) -> dict:
    """The TOML document at ``path``; ``what`` names the file in the errors (``"limits file"``)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder; expected a TOML file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{what} not found: {path}") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {path} is not a text (UTF-8) TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise FileFormatError(f"{what} {path} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read: {exc.strerror}") from None
