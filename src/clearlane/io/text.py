"""Text files a user hands us (camera profiles, label files, manifests), decoded as their
editor wrote them."""

from __future__ import annotations

import codecs
from pathlib import Path

from ..errors import ClearlaneError

#: byte-order marks, longest first (UTF-32's LE mark begins with UTF-16's)
_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32"),
    (codecs.BOM_UTF32_BE, "utf-32"),
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16"),
    (codecs.BOM_UTF16_BE, "utf-16"),
)


def decode_text(data: bytes, *, source: str) -> str:
    """``data`` as text: UTF-8, or whatever its byte-order mark says (Windows PowerShell's
    ``>`` writes UTF-16 with one, Notepad UTF-8 with one).

    Raises:
        ClearlaneError: neither (an image or other binary file given where text goes), in
            one line naming ``source``.
    """
    encoding = next((enc for bom, enc in _BOMS if data.startswith(bom)), "utf-8")
    try:
        return data.decode(encoding)
    except UnicodeDecodeError:
        raise ClearlaneError(
            f"{source}: not a text file (neither UTF-8 nor UTF-16/32 with a byte-order mark)"
        ) from None


def read_text(path: str | Path) -> str:
    """The text of the file ``path`` (:func:`decode_text`)."""
    return decode_text(Path(path).read_bytes(), source=str(path))
