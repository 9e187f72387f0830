"""core.options.given: drops None and nothing else, so a command passes only what the user gave."""
from core.options import given


def test_given_drops_only_none():
    assert given(a=None, b=0, c=False, d="", e=(), f=0.0, g=1.5) == {"b": 0, "c": False, "d": "", "e": (),
                                                                       "f": 0.0, "g": 1.5}
    assert given() == {} and given(x=None) == {}
