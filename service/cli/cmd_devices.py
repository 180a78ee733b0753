"""``aural-servo devices``: list the capture devices PortAudio sees (ALSA PCMs included)."""

from __future__ import annotations

import argparse

from service.sources.alsa import list_input_devices


def _handler(args: argparse.Namespace) -> int:
    devices = list_input_devices()
    if not devices:
        print("no capture devices (check ~/.asoundrc, /dev/snd and that PortAudio sees ALSA)")
        return 0
    print("index | name | host API | input channels | default rate [Hz]")
    for d in devices:
        print(
            f"{d['index']:5d} | {d['name']} | {d['hostapi']} | {d['max_input_channels']} | "
            f"{d['default_samplerate']:.0f}"
        )
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "devices",
        help="list capture devices (name or index for "
        "'record --source alsa --device' and the alsa source)",
    )
    parser.set_defaults(handler=_handler)
