"""No function in hdl/ is longer than :data:`LIMIT` lines: a longer ``elaborate`` is split into
named components or helper methods. Measured with :mod:`ast`, from the ``def`` line (decorators not
counted) to the function's last line, nested functions included in their parent's length and checked
on their own as well."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parent.parent
HDL = ROOT / "hdl"
LIMIT = 150

#: Files allowed over the limit (none).
ALLOWED: set[str] = set()


def long_functions(path: pathlib.Path, limit: int = LIMIT) -> list[tuple[str, int, int]]:
    """``(qualified name, first line, length)`` of every function in ``path`` longer than ``limit`` lines."""
    out = []

    def visit(node, prefix):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    length = child.end_lineno - child.lineno + 1
                    if length > limit:
                        out.append((name, child.lineno, length))
                visit(child, name + ".")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(), filename=str(path)), "")
    return out


def test_the_check_finds_a_long_function(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(LIMIT))
    p = tmp_path / "m.py"
    p.write_text(f"class A:\n    def short(self):\n        return 1\n\n    def f(self):\n{body}\n".replace(
        "\n    x", "\n        x"))
    assert long_functions(p) == [("A.f", 5, LIMIT + 1)]
    assert long_functions(p, limit=LIMIT + 1) == []


def test_no_long_functions_in_hdl():
    files = sorted(HDL.rglob("*.py"))
    assert files
    found = {}
    for p in files:
        rel = p.relative_to(ROOT).as_posix()
        long = long_functions(p)
        if long and rel not in ALLOWED:
            found[rel] = long
    assert not found, f"functions over {LIMIT} lines (split them into components or helpers): {found}"

