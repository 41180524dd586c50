"""tools/mutation.py's constants harness: which named values it finds and how it moves them."""

import ast
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


SOURCE = '''
import math
from dataclasses import dataclass
__all__ = ["A"]
A = 3
B: float = math.radians(2.0)
C = "text"
D = True
E = some_call()
@dataclass(frozen=True)
class K:
    x: float = 0.0
    y: int = -4
    z: float
class Plain:
    name = "osqp"
'''


def test_named_values_are_the_constants_and_defaults(tool):
    labels = [label for label, _ in tool.named_values(ast.parse(SOURCE))]
    assert labels == ["A", "B", "C", "D", "E", "dataclass K.x", "dataclass K.y", "Plain.name"]


@pytest.mark.parametrize("label, moved", [
    ("A", "A = 4"), ("B", "B: float = math.radians(3.0)"), ("C", "C = 'text_mutated'"), ("D", "D = False"),
    ("dataclass K.x", "x: float = 1.0"), ("dataclass K.y", "y: int = -5"),
])
def test_perturb_moves_the_first_literal(tool, label, moved):
    tree = ast.parse(SOURCE)
    node = dict(tool.named_values(tree))[label]
    assert tool.perturb(node) is not None
    assert moved in ast.unparse(tree)


def test_nothing_to_move_is_reported(tool):
    tree = ast.parse(SOURCE)
    assert tool.perturb(dict(tool.named_values(tree))["E"]) is None


def test_every_module_and_test_file_exists(tool):
    for name, (source, tests) in tool.MODULES.items():
        assert (ROOT / source).is_file(), name
        assert all((ROOT / t).is_file() for t in tests), name
