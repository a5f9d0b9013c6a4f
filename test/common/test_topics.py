"""The graph's topic names exist once (hexo_common.topics): no node, tool or reader spells one."""
import ast
import pathlib

from hexo_common import topics

SRC = pathlib.Path(__file__).resolve().parents[2] / "src"
# The Foxglove layout writes Foxglove message paths and a user script (its own syntax, generated
# into config/foxglove and checked against the bags by test/foxglove/test_layout.py).
FOREIGN_SYNTAX = {"hexo_motion/hexo_motion/foxglove/layout.py"}


def _docstrings(tree):
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                yield first.value


def test_no_topic_name_is_spelled_outside_the_topics_module():
    spelled = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel.endswith("hexo_common/topics.py") or rel in FOREIGN_SYNTAX:
            continue
        tree = ast.parse(path.read_text())
        docs = {id(d) for d in _docstrings(tree)}
        spelled += [f"{rel}:{n.lineno} {n.value}" for n in ast.walk(tree)
                    if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs
                    and n.value.startswith(("/hexo/", "/diagnostics"))]
    assert not spelled, "use hexo_common.topics instead of: " + "; ".join(spelled)


def test_names_are_absolute_and_unique():
    names = [v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)]
    assert len(names) == len(set(names)) and all(n.startswith("/") for n in names)
    assert set(topics.GRAPH) <= set(names) and len(topics.FOOT_IMU) == 2
