"""`hexo-keygen [PATH]`: create the deployment's command signing key (hexo_common/signing.py).

PATH defaults to $HEXO_KEY_FILE, else ~/.config/hexo/command.key. The file gets 32 random bytes as
64 hex characters, mode 0600 from its creation on (a missing parent folder is created with mode
0700). The key itself is never printed. An existing key is never overwritten (there is no
--force): every node of the deployment signs or verifies with it, so replacing it is a deliberate
act (delete the file yourself, then distribute the new one to every machine).

Exit status: 0 created, 2 error (message on stderr: the file exists, or cannot be written).
"""
from __future__ import annotations

import argparse
import sys

from hexo_common.signing import SigningKeyError, create_key_file, default_key_path, load_key


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hexo-keygen", description=__doc__.split("\n\n")[0],
                                epilog="The same file must be given to every node (parameter key_file).")
    p.add_argument("path", nargs="?", default=None,
                   help=f"key file to create (default: $HEXO_KEY_FILE or ~/.config/hexo/command.key; "
                        f"here: {default_key_path()})")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    path = args.path or default_key_path()
    try:
        create_key_file(path)
        load_key(path)  # what every node will do at start: fails here, not later, if e.g. the fs ignores modes
    except SigningKeyError as e:
        print(f"hexo-keygen: error: {e}", file=sys.stderr, flush=True)
        return 2
    print(f"created command key {path} (mode 0600). Give this same file to every node of the deployment "
          f"(parameter key_file, or $HEXO_KEY_FILE); anyone who can read it can command the joints.", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
