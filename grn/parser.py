"""The ``grn`` command's argument parser: usage errors in one line, with a did-you-mean for a misspelt choice."""
from __future__ import annotations

import argparse
import difflib
import re


class OneLineParser(argparse.ArgumentParser):
    """Errors in one line, without the usage: ``grn run: error: --workers must be >= 0, got -1``."""

    def error(self, message: str):
        m = re.match(r"argument (\S+): (must be .*)", message)
        text = f"{m[1]} {m[2]}" if m else message.removeprefix("argument ")
        choice = re.match(r"(\S+): invalid choice: '(.*)' \(choose from (.*)\)$", text)
        if choice:
            names = re.findall(r"'([^']*)'", choice[3])
            match = difflib.get_close_matches(choice[2], names, n=1)
            what = "command" if choice[1] == "COMMAND" or choice[1].endswith("_command") else choice[1]
            text = (f"unknown {what} {choice[2]!r}" + (f" (did you mean {match[0]}?)" if match else "")
                    + f"; one of: {', '.join(names)}")
        if "required" in text or "unrecognized" in text:
            text += f" (`{self.prog} --help` lists them)"
        self.exit(2, f"{self.prog}: error: {text}\n")
