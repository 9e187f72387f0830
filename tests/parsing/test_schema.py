"""The attribute schemas: the FINA dive-number grammar round-trips, refuses what it does not know, validates on load."""
from __future__ import annotations

import pytest

from parsing.errors import AttributeValueError, MissingFileError, SchemaError
from parsing.schema import available_schemas, load_schema, parse_schema


@pytest.fixture(scope="module")
def diving():
    return load_schema("diving")


def test_every_valid_dive_number_round_trips(diving):
    combos = diving.valid()
    labels = [diving.encode(a) for a in combos]
    assert len(set(labels)) == len(labels) > 2000
    for a, lab in zip(combos, labels):
        assert diving.decode(lab) == a
        assert diving.encode(diving.decode(lab)) == lab


@pytest.mark.parametrize("number, attrs", [
    ("105B", dict(direction="forward", flying="no", somersaults="2.5", twists="0", position="B", armstand="no")),
    ("5132D", dict(direction="forward", somersaults="1.5", twists="1", position="D", armstand="no", flying="no")),
    ("5337D", dict(direction="reverse", somersaults="1.5", twists="3.5", position="D", armstand="no", flying="no")),
    ("207C", dict(direction="back", flying="no", somersaults="3.5", twists="0", position="C", armstand="no")),
    ("113C", dict(direction="forward", flying="yes", somersaults="1.5", twists="0", position="C", armstand="no")),
    ("626C", dict(direction="back", armstand="yes", somersaults="3", twists="0", position="C", flying="no")),
    ("6243D", dict(direction="back", armstand="yes", somersaults="2", twists="1.5", position="D", flying="no")),
])
def test_fina_examples(diving, number, attrs):
    assert diving.encode(attrs) == number
    assert diving.decode(number) == {n: attrs[n] for n in diving.names}


def test_unknown_value_or_attribute_is_refused_by_name(diving):
    a = diving.decode("105B")
    with pytest.raises(AttributeValueError, match=r"unknown position 'E'"):
        diving.encode(dict(a, position="E"))
    with pytest.raises(AttributeValueError, match=r"no attribute 'spin'"):
        diving.encode(dict(a, spin="1"))
    with pytest.raises(AttributeValueError, match=r"'105E' is not a valid dive number"):
        diving.decode("105E")


def test_invalid_combination_names_the_combination(diving):
    # free position is for twisting dives only; there is no inward armstand
    with pytest.raises(AttributeValueError, match=r"position=D.*position D not allowed") as e:
        diving.encode(diving.decode("105B") | {"position": "D"})
    assert "\n" not in str(e.value)
    with pytest.raises(AttributeValueError, match=r"direction=inward, armstand=yes"):
        diving.encode(diving.decode("626C") | {"direction": "inward"})


def test_packaged_schemas_load_and_vault_round_trips():
    assert {"diving", "vault"} <= set(available_schemas())
    vault = load_schema("vault")
    for lab in vault.labels():
        assert vault.encode(vault.decode(lab)) == lab
    assert vault.decode("Yurchenko 1/2 on, 1 salto backward stretched with 2.5 twist")["twists"] == "2.5"


def _doc(**over):
    doc = {"name": "t", "version": "1", "label": "code",
           "attributes": [{"name": "a", "values": ["x", "y"], "codes": ["1", "2"]},
                          {"name": "b", "values": ["p", "q"], "codes": ["P", "Q"]}],
           "forms": [{"name": "f", "pattern": ["a", "b"]}]}
    doc.update(over)
    return doc


def test_schema_validation_names_the_problem(tmp_path):
    assert parse_schema(_doc()).labels() == ["1P", "1Q", "2P", "2Q"]
    bad = [
        (_doc(forms=[{"name": "f", "pattern": ["a", "b"], "allowed": {"a": ["z"]}}]), "allows unknown a 'z'"),
        (_doc(forms=[{"name": "f", "pattern": ["a"]}]), "leaves attribute 'b' undetermined"),
        (_doc(forms=[{"name": "f", "pattern": ["a", "c"]}]), "unknown attribute 'c'"),
        (_doc(forms=[{"name": "f", "pattern": ["a", "b"]}, {"name": "g", "pattern": ["a", "=P"], "fixed": {"b": "q"}}]),
         "spelled by two attribute sets"),
        (_doc(attributes=[{"name": "a", "values": ["x", "y"], "codes": ["1"]},
                          {"name": "b", "values": ["p"], "codes": ["P"]}]), "one code"),
    ]
    for doc, msg in bad:
        with pytest.raises(SchemaError, match=msg):
            parse_schema(doc, "s.toml")
    p = tmp_path / "broken.toml"
    p.write_text("name = [")
    with pytest.raises(SchemaError, match="broken.toml: not a readable TOML schema"):
        load_schema(p)
    with pytest.raises(MissingFileError, match="no attribute schema for 'curling'"):
        load_schema("curling")
