"""The schema's codes agree with the core's results, and its colours with its hex table."""

import numpy as np

from eigengrad import critical, schema


def test_kind_codes_are_the_critical_point_codes():
    for label, code in critical.CODES.items():
        assert schema.Kind(code).label == label
        assert schema.Kind.from_label(label) == code
    for code, label in enumerate(critical.KINDS):
        assert schema.Kind(code).label == label


def test_kind_from_unknown_label_is_refused():
    import pytest

    with pytest.raises(ValueError, match="unknown kind 'peak'"):
        schema.Kind.from_label("peak")


def test_colours_match_hex_and_cover_the_critical_kinds():
    assert set(schema.KIND_COLOURS) == set(schema.CRITICAL_KINDS)
    for kind, rgb in schema.KIND_COLOURS.items():
        hex_rgb = np.array([int(schema.KIND_HEX[kind][i:i + 2], 16) / 255 for i in (1, 3, 5)])
        assert np.abs(np.array(rgb) - hex_rgb).max() <= 5e-4
    assert len(set(schema.KIND_COLOURS.values())) == 3


def test_result_properties_are_distinct_identifiers():
    names = schema.RESULT_PROPERTIES
    assert len(set(names)) == len(names)
    assert all(name.isidentifier() and name.startswith("eigengrad_") for name in names)
    assert set(schema.MAIN_RESULT.values()) <= set(names)
