"""The package's surface: every public name documented and in the stub."""

import ast
import os

import revdmp

STUB = os.path.join(os.path.dirname(revdmp.__file__), "__init__.pyi")


def stub_names():
    tree = ast.parse(open(STUB).read())
    top, members = set(), {}
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            top.add(node.name)
        if isinstance(node, ast.ClassDef):
            members[node.name] = {n.name for n in node.body if isinstance(n, ast.FunctionDef)} | \
                {n.target.id for n in node.body if isinstance(n, ast.AnnAssign)}
        if isinstance(node, ast.ImportFrom):
            top |= {a.asname or a.name for a in node.names}
    return top, members


def test_every_public_name_is_in_the_stub_and_documented():
    top, members = stub_names()
    for name in revdmp.__all__:
        obj = getattr(revdmp, name)
        assert name in top, f"{name} missing from __init__.pyi"
        assert obj.__doc__ and len(obj.__doc__.strip()) > 20, f"{name} has no docstring"
    for cls in ("Demonstration", "Model", "System", "Trajectory"):
        public = {n for n in dir(getattr(revdmp, cls)) if not n.startswith("_")}
        assert public <= members[cls], f"{cls}: {public - members[cls]} missing from the stub"
        for n in public:
            assert getattr(getattr(revdmp, cls), n).__doc__, f"{cls}.{n} has no docstring"
