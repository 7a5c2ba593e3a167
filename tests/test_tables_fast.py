"""The text-table fast paths read what the slow ones read: fields as csv splits them, and
values converted to SI as one by one, the first faulty cell reported."""

from __future__ import annotations

import csv
import io

import pytest
from hypothesis import given
from hypothesis import strategies as st

from multiscale.errors import RecordingError
from multiscale.recordings import read_crushing
from multiscale.tables import _split


def _csv_fields(line: str, delimiter: str) -> list[str] | None:
    """The csv reading ``_split`` stands for (strict; None where csv cannot read it)."""
    try:
        return [f.strip() for f in next(csv.reader(io.StringIO(line), delimiter=delimiter,
                                                   strict=True))]
    except (csv.Error, StopIteration):
        return None


@given(st.text(alphabet=st.sampled_from(list('a1.,;\t |\\\'"#-e\x0b\x0c\u2028\x85é ')),
               max_size=30),
       st.sampled_from([",", ";", "\t", "|", " "]))
def test_split_is_csv(line, delimiter):
    assert _split(line, delimiter) == _csv_fields(line, delimiter)


def test_split_of_a_field_beyond_csvs_limit_is_refused_as_csv_refuses_it():
    line = "x" * (csv.field_size_limit() + 1)
    assert _split(line, ",") is None and _csv_fields(line, ",") is None


def test_crushing_values_in_si_bit_for_bit(tmp_path):
    forces = ["55.2", "0.1", "1e-3", "123.456", "7"]
    text = "particle_id,diameter_mm,crushing_force_kN,broken\n" + "".join(
        f"{i},4.{i},{f},1\n" for i, f in enumerate(forces, 1))
    (tmp_path / "crushing.csv").write_text(text, encoding="utf-8")
    ds = read_crushing(tmp_path / "crushing.csv")
    assert ds.crushing_force.values.tolist() == [float(f) * 1000.0 for f in forces]
    assert ds.diameter.values.tolist() == [float(f"4.{i}") * 0.001 for i in range(1, 6)]


@pytest.mark.parametrize(("cells", "line", "what"), [
    (["1e306", "2", "abc"], 2, "overflows in SI"),  # an overflow before a text cell
    (["1", "abc", "1e306"], 3, "is not a finite number"),  # a text cell before an overflow
    (["1", "2", "1e306"], 4, "overflows in SI"),
])
def test_first_faulty_cell_is_reported(tmp_path, cells, line, what):
    text = "particle_id,diameter_mm,crushing_force_kN,broken\n" + "".join(
        f"{i},4.0,{c},1\n" for i, c in enumerate(cells, 1))
    (tmp_path / "crushing.csv").write_text(text, encoding="utf-8")
    with pytest.raises(RecordingError) as excinfo:
        read_crushing(tmp_path / "crushing.csv", min_tests=1)
    assert excinfo.value.line == line and what in str(excinfo.value)
