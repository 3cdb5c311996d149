"""The package's house rules (ARCHITECTURE.md, *House rules*), checked on the source.

- A command line (``egeso_smc_ros/*.py`` with a ``main``) is at most :data:`MAX_COMMAND_LINES`
  lines: it parses, calls a library and prints.
- A node module (``egeso_smc_ros/nodes/*.py`` defining a node class) is at most
  :data:`MAX_NODE_LINES` lines, with a docstring for the module and each node class: the node is
  the wiring of its role; its logic is in plain classes (e.g. ``nodes/plant_stepping.py``).
- A function of the package is at most :data:`MAX_FUNCTION_LINES` lines
  (``def`` to its last line, docstring included), unless the comment block right above its
  ``def`` (or above its decorators) contains :data:`MARKER` and says why it must be one piece.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "egeso_smc_ros"
MAX_COMMAND_LINES = 150
MAX_NODE_LINES = 300
#: The base classes that make a class a ROS node.
NODE_BASES = {"Node", "LifecycleNode"}
MAX_FUNCTION_LINES = 80
MARKER = "# one piece:"


def _functions(tree: ast.AST) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]


def _marked(lines: list[str], node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """True when the comment block right above the function (its decorators included) holds
    the marker."""
    first = min([node.lineno, *(d.lineno for d in node.decorator_list)]) - 1  # 0-based
    i = first - 1
    while i >= 0 and lines[i].strip().startswith("#"):
        if MARKER in lines[i]:
            return True
        i -= 1
    return False


def long_functions(path: Path) -> list[str]:
    """``name (n lines)`` of each function of ``path`` over the limit without the marker."""
    text = path.read_text()
    lines = text.splitlines()
    found = []
    for node in _functions(ast.parse(text)):
        length = (node.end_lineno or node.lineno) - node.lineno + 1
        if length > MAX_FUNCTION_LINES and not _marked(lines, node):
            found.append(f"{node.name} ({length} lines, line {node.lineno})")
    return found


def command_lines() -> list[Path]:
    """The command-line modules: the package's top-level modules with a ``main``."""
    out = []
    for path in sorted(PACKAGE.glob("*.py")):
        tree = ast.parse(path.read_text())
        if any(isinstance(n, ast.FunctionDef) and n.name == "main" for n in tree.body):
            out.append(path)
    return out


def test_command_lines_are_thin() -> None:
    paths = command_lines()
    assert {p.stem for p in paths} >= {"sweep", "reproduce", "bringup", "compare", "analyze"}
    too_long = {p.name: n for p in paths if (n := len(p.read_text().splitlines())) > MAX_COMMAND_LINES}
    assert not too_long, f"command lines over {MAX_COMMAND_LINES} lines: {too_long}"


def node_classes(tree: ast.Module) -> list[ast.ClassDef]:
    """The module's classes that derive directly from rclpy's Node or LifecycleNode."""
    classes = [n for n in tree.body if isinstance(n, ast.ClassDef)]
    return [c for c in classes if any(isinstance(b, ast.Name) and b.id in NODE_BASES for b in c.bases)]


def node_modules() -> dict[Path, ast.Module]:
    """The node modules: ``egeso_smc_ros/nodes/*.py`` that define a node class."""
    trees = {path: ast.parse(path.read_text()) for path in sorted((PACKAGE / "nodes").glob("*.py"))}
    return {path: tree for path, tree in trees.items() if node_classes(tree)}


def test_node_modules_are_thin_and_documented() -> None:
    modules = node_modules()
    nodes = {
        "plant_simulator",
        "hardware_bridge",
        "controller",
        "observer",
        "reference_generator",
        "recorder",
    }
    assert {p.stem for p in modules} >= nodes  # the walk found the nodes
    too_long = {p.name: n for p in modules if (n := len(p.read_text().splitlines())) > MAX_NODE_LINES}
    assert not too_long, (
        f"node modules over {MAX_NODE_LINES} lines (move their logic to plain classes): {too_long}"
    )
    undocumented = [p.name for p, tree in modules.items() if not ast.get_docstring(tree)]
    undocumented += [
        c.name for tree in modules.values() for c in node_classes(tree) if not ast.get_docstring(c)
    ]
    assert not undocumented, f"node modules or classes without a docstring: {undocumented}"


def test_a_node_class_is_told_by_its_base() -> None:
    tree = ast.parse(
        "class A(Node):\n    pass\nclass B(LifecycleNode):\n    pass\nclass C(object):\n    pass\n"
    )
    assert [c.name for c in node_classes(tree)] == ["A", "B"]


def test_functions_are_short_or_say_why_not() -> None:
    checked, found = 0, {}
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE).as_posix()
        checked += 1
        if long := long_functions(path):
            found[relative] = long
    assert checked > 30  # the walk found the package
    assert not found, (
        f"functions over {MAX_FUNCTION_LINES} lines without a '{MARKER} <why>' comment above "
        f"their def: {found}"
    )


def test_the_marker_is_read_from_the_comment_block_above_the_def(tmp_path: Path) -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    source = tmp_path / "m.py"
    source.write_text(f"def plain():\n{body}\n\n# one piece: a reason\n# more of it\ndef marked():\n{body}")
    assert long_functions(source) == [f"plain ({MAX_FUNCTION_LINES + 1} lines, line 1)"]
