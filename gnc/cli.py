"""Command-line helpers shared by the toolkit's CLIs."""

from __future__ import annotations

import argparse
import sys


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line on stderr and exit 2.

    argparse prints the whole usage block before the error; a user (or a script reading
    stderr) gets the error and where to look instead.
    """

    def error(self, message: str):  # noqa: D401 - argparse's name
        print(f"error: {self.prog}: {message} (see --help)", file=sys.stderr)
        raise SystemExit(2)
