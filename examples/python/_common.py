"""Shared bits of the examples: where figures go and where the data is."""

import os
import sys
import tempfile


def figure_dir() -> str:
    """The directory given as the first argument, else $REVDMP_FIGURE_DIR,
    else a new temporary directory."""
    if len(sys.argv) > 1:
        d = sys.argv[1]
    elif os.environ.get("REVDMP_FIGURE_DIR"):
        d = os.environ["REVDMP_FIGURE_DIR"]
    else:
        d = tempfile.mkdtemp(prefix="revdmp-figures-")
    os.makedirs(d, exist_ok=True)
    return d


def data_file(relative: str) -> str:
    """A file of the real data set ($REVDMP_DATA_DIR, e.g. /work/shared/data)."""
    root = os.environ.get("REVDMP_DATA_DIR")
    if not root:
        sys.exit("set REVDMP_DATA_DIR to the data directory (lasa/, robot3d/, ur_pose/)")
    path = os.path.join(root, relative)
    if not os.path.exists(path):
        sys.exit(f"{path}: not found (REVDMP_DATA_DIR={root})")
    return path
