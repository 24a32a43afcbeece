"""params.json: the three parameters, inside their bounds, or a one-line error."""

from __future__ import annotations

import json

import pytest

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.params import DehazeParams, load_params


def test_reads_the_three_parameters_and_ignores_the_rest(tmp_path):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"W_d": 0.1, "omega": 0.8, "t0": 0.2, "fade": 0.4, "history": [1, 2]}))
    assert load_params(path) == DehazeParams(W_d=0.1, omega=0.8, t0=0.2)


@pytest.mark.parametrize(
    "content, message",
    [
        ("{", "not readable JSON"),
        ("[1, 2]", "JSON object"),
        ('{"W_d": 0.1, "omega": 0.8}', "lacks t0"),
        ('{"W_d": 0.9, "omega": 0.8, "t0": 0.1}', "outside its bounds"),
        ('{"W_d": "a", "omega": 0.8, "t0": 0.1}', "finite number"),
        ('{"W_d": NaN, "omega": 0.8, "t0": 0.1}', "finite number"),
    ],
)
def test_bad_files_say_what_is_wrong(tmp_path, content, message):
    path = tmp_path / "params.json"
    path.write_text(content)
    with pytest.raises(FogsightError, match=message):
        load_params(path)


def test_missing_file(tmp_path):
    with pytest.raises(FogsightError, match="does not exist"):
        load_params(tmp_path / "none.json")
