"""drivers.schema refuses YAML aliases that expand a small text into a huge document (a
"billion laughs"), or that refer to themselves, before anything is built from it."""

from __future__ import annotations

import time

import pytest

from drivers.errors import ConfigError
from drivers.schema import MAX_YAML_NODES, load_yaml, parse_yaml


def bomb(levels: int = 9, width: int = 9) -> str:
    lines = ["a0: &a0 [" + ", ".join(['"lol"'] * width) + "]"]
    for k in range(1, levels):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * width) + "]")
    return "\n".join(lines) + f"\nrange_m: *a{levels - 1}\n"


def test_an_alias_bomb_is_refused_quickly_naming_the_file(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(bomb())
    assert len(path.read_bytes()) < 600  # 9**9 leaves
    t0 = time.process_time()
    with pytest.raises(ConfigError, match=r"bomb\.yaml: config file refused: its aliases .* "
                       r"expand it to more than 100000 nodes"):  # fmt: skip
        load_yaml(path, "config file")
    # a bound, not a timing test: the unchecked load and message took ~10 s and ~1 GB
    assert time.process_time() - t0 < 5.0


def test_through_the_cli_it_is_a_config_error(tmp_path):
    from robot_app.cli import main

    path = tmp_path / "bomb.yaml"
    path.write_text(bomb())
    assert main(["sim", "--config", str(path), "--log-dir", str(tmp_path / "logs")]) == 2


def test_a_recursive_alias_is_refused():
    with pytest.raises(ConfigError, match=r"line 2 contains an alias \(\*name\) to itself"):
        parse_yaml("x: 1\na: &a [1, *a]\n", "r.yaml")


def test_ordinary_aliases_and_merges_still_load():
    assert parse_yaml("a: &a {x: 1, y: 2}\nb: {<<: *a, x: 3}\nc: [*a, *a]") == {
        "a": {"x": 1, "y": 2},
        "b": {"x": 3, "y": 2},
        "c": [{"x": 1, "y": 2}, {"x": 1, "y": 2}],
    }
    # a small expansion passes; just over the bound does not
    small = bomb(levels=5, width=8)  # 8**5 = 32768 leaves, ~75000 nodes in all
    assert len(parse_yaml(small)["range_m"]) == 8
    with pytest.raises(ConfigError, match="more than"):
        parse_yaml(bomb(levels=6, width=7))  # 7**6 = 117649 leaves


@pytest.mark.slow
def test_a_large_document_without_aliases_is_not_refused():
    n = MAX_YAML_NODES + 10
    text = "points: [" + ",".join(["1"] * n) + "]\n"
    assert len(parse_yaml(text)["points"]) == n
