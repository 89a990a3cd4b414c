"""Who puts the board in front of the rig: the user (interactive) or a scripted mover.

A station gives the rig configuration each calibration step runs on (a simulator swaps
its scene for the board) and, pose by pose, gets the board into place."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Protocol

from ..config import RigConfig
from ..errors import ConfigError
from ..rig import Rig


@dataclass(frozen=True)
class PoseAdvice:
    """What the wizard says before the next pose, and whether it has enough already."""

    text: str
    enough: bool = False


STEPS = ("exposure", "latency", "response", "camera", "projector", "stereo", "turntable", "validate")


class Station(Protocol):
    def config_for(self, step: str) -> RigConfig:
        """The rig configuration the step runs on."""
        ...

    def poses(self, step: str, rig: Rig, hint: Callable[[], PoseAdvice]) -> Iterator[float]:
        """Yield once the board is in place for each new pose; for the turntable step
        yield the table angle (radians) to turn to. ``hint`` says which pose to add, and
        when coverage and error are good enough (an interactive station then stops)."""
        ...


NEEDS_TERMINAL = ("the calibration wizard asks you to place the board and press Enter, but its "
                  "input is closed: run it in a terminal, or use --auto on a sim rig")


class InteractiveStation:
    """Asks the user to place the board and press Enter; 'd' finishes the step, and so
    does the wizard once coverage and error are good enough. Closed input (a script
    with stdin from /dev/null) is a ConfigError, not an EOFError traceback."""

    def __init__(self, config: RigConfig, ask: Callable[[str], str] = input,
                 table_angles_deg: tuple[float, ...] = (-45, -30, -15, 0, 15, 30, 45)) -> None:
        self.config = config
        self._ask = ask
        self.table_angles_deg = table_angles_deg

    def ask(self, prompt: str) -> str:
        """The user's answer to ``prompt``; ConfigError when there is no one to answer."""
        try:
            return self._ask(prompt)
        except EOFError:
            raise ConfigError(NEEDS_TERMINAL) from None

    def config_for(self, step: str) -> RigConfig:
        return self.config

    def poses(self, step: str, rig: Rig, hint: Callable[[], PoseAdvice]) -> Iterator[float]:
        import math

        if step == "turntable":
            self.ask("Stand the board on the turntable facing the camera, then press Enter ")
            for a in self.table_angles_deg:
                yield math.radians(a)
            return
        if step == "two-plane":
            self.ask("Put the two-plane object in view, its edge at the image centre, then press Enter ")
            yield 0.0
            return
        if step == "validate":
            self.ask("Put the validation artefact (spheres and plane) in view, then press Enter ")
            yield 0.0
            return
        if step == "response":
            self.ask("Put a matte white card (or the board's white back) in front of the projector, "
                     "then press Enter ")
            yield 0.0
            return
        n = 0
        while True:
            advice = hint()
            if advice.enough:
                self.ask(f"{advice.text} Press Enter to calibrate ")
                return
            answer = self.ask(f"Pose {n + 1}: {advice.text} Press Enter to capture, d when done ")
            if answer.strip().lower().startswith("d"):
                return
            n += 1
            yield 0.0


def station_for(config: RigConfig, board: Any, auto: bool, artefact: Any = None) -> Station:
    """Who places the board: the sim's scripted mover (``auto`` on a sim rig; it puts
    ``artefact`` in front of the rig for the validate step) or the user."""
    if not auto:
        return InteractiveStation(config)
    if not config.is_sim:
        raise ConfigError("--auto needs a sim rig (a scripted board mover); on real hardware "
                          "run the wizard without --auto and place the board when asked")
    module = importlib.import_module("sim.board_mover")  # scanner reaches sim only by name
    return module.SimStation(config, board, artefact=artefact)
