"""One shared check of a refusal: the one-line message of an expected exception."""

from __future__ import annotations

import warnings

import pytest


def refused(exc_type, call, *needles: str) -> str:
    """The one-line message of ``call()``'s ``exc_type``, which must contain every needle;
    numpy warnings are errors meanwhile (a warning before the refusal is a failure)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(exc_type) as info:
            call()
    text = str(info.value)
    assert "\n" not in text, text
    for needle in needles:
        assert needle in text, (needle, text)
    return text
