"""`read_text`: a UTF-8 text file the user named, its failures as one line each (the readers of
TOML and JSON inputs parse what it returns)."""

from __future__ import annotations

from pathlib import Path

from racecli.errors import FileFormatError, InputError


def read_text(path: str | Path, what: str, expected: str) -> str:
    """The text of ``path``; ``what`` names the file in the errors (``"limits file"``),
    ``expected`` what it should be (``"a TOML file"``)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{what} {path} is a folder; expected {expected}")
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{what} not found: {path}") from None
    except UnicodeDecodeError:
        raise FileFormatError(f"{what} {path} is not UTF-8 text; expected {expected}") from None
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read: {exc.strerror}") from None
