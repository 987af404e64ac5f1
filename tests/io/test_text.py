"""Text files as users' editors write them."""

from __future__ import annotations

import codecs

import pytest

from clearlane.errors import ClearlaneError
from clearlane.io.text import decode_text

TEXT = '{"name": "dashcam \u00e9t\u00e9", "rows": [1, 2]}\n'


@pytest.mark.parametrize(
    "encoded",
    [
        TEXT.encode("utf-8"),
        codecs.BOM_UTF8 + TEXT.encode("utf-8"),
        TEXT.encode("utf-16"),  # PowerShell's `>`: a BOM, then little-endian pairs
        codecs.BOM_UTF16_BE + TEXT.encode("utf-16-be"),
        TEXT.encode("utf-32"),
    ],
    ids=["utf-8", "utf-8 bom", "utf-16 le", "utf-16 be", "utf-32"],
)
def test_the_same_text_from_each_encoding_an_editor_writes(encoded):
    assert decode_text(encoded, source="f.json") == TEXT


@pytest.mark.parametrize(
    "data",
    [b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", TEXT.encode("latin-1"), b"\xff\xfe{"],
    ids=["png", "latin-1", "truncated utf-16"],
)
def test_what_is_not_such_text_is_one_error_naming_the_file(data):
    with pytest.raises(ClearlaneError, match=r"^f\.json: not a text file"):
        decode_text(data, source="f.json")
