#!/usr/bin/env python3
"""Print the bus-load table of config/hexo.dbc from the source tree (same as `hexo-can-budget`)."""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "src" / "hexo_can_bridge"))
from hexo_can_bridge.budget import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
