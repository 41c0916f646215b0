"""`legnav label gui`: the labelling GUI (learning/labels/gui), a local web app."""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

GUI_EXAMPLE = "legnav label gui logs/real/walk_003.mcap --port 8000"


def register(sub: Any) -> None:
    from ..flags import command_group
    from ..flags import PORT, Float

    _, group = command_group(sub, "label", "label the actions of human demonstrations (GUI, IDM, optical flow)")
    p = group.add_parser(
        "gui",
        help="label steps by hand in a local web app; every keypress is saved at once",
        description=textwrap.fill(
            "Open http://127.0.0.1:PORT in a browser: each step's frames from every camera beside the "
            "next step's; keys W/A/S/D or arrows = forward/left/backward/right, Space or X = stay, "
            "Enter = accept the IDM/FLOW pre-fill, Z or Backspace = undo, N = next unlabelled, "
            "J/K or PageDown/PageUp = move without labelling. Each label is appended to "
            "<log>.labels.mcap (source GUI) and flushed at once; the log itself is never touched. "
            "Reopening resumes where you left off; IDM/FLOW labels pre-fill and disagreements show.",
            88,
        )
        + f"\n\nExample:\n  {GUI_EXAMPLE}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--port", type=PORT, default=8000, help="port to listen on (default 8000; 0 picks a free one)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument(
        "--tolerance",
        type=Float(0, 60, lo_open=True),
        default=0.1,
        metavar="S",
        help="frame-to-step matching tolerance (default 0.1 s)",
    )
    p.set_defaults(func=_gui)


def _gui(args: argparse.Namespace) -> int:
    from .labels.gui.server import GuiConfig, serve

    return serve(GuiConfig(log=args.log, host=args.host, port=args.port, tolerance_s=args.tolerance))
