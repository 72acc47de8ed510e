"""A worker's game slots: one process each (`worker.slot`), and which job each plays.

A slot's process reports on its own thread; its answers, and its death, reach the
worker's one event queue as (WorkerEvent.SLOT, SlotAnswer). Each answer names the process that
gave it (a serial number unique in the worker), so that an answer from a process the
slot has already replaced (a death reported twice: once by a failed write, once by the
reader) is ignored, and a slot is restarted once per death, orphaning no process.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from cornerfarm.common import messages
from cornerfarm.worker.events import WorkerEvent
from cornerfarm.worker.slot import PARENT_ENV

STOP_WAIT_S = 10.0
"""How long a stopping slot has to end its game before its process group is killed."""


@dataclass
class GameSlot:
    index: int
    process: subprocess.Popen[str]
    serial: int
    """Which of the pool's processes this is (the n-th started)."""
    job: messages.Job | None = None
    started: float = 0.0
    signalled: bool = False
    """Sent SIGTERM to stop its game: it takes no new job, and is started anew on its
    next answer (its game may have ended just before the signal)."""


@dataclass(frozen=True)
class SlotAnswer:
    """What the process `serial` of slot `index` said: a game's answer, or its death."""

    index: int
    serial: int
    answer: dict[str, Any]

    @property
    def died(self) -> bool:
        return bool(self.answer.get("died"))


class SlotPool:
    """The slots of one worker."""

    def __init__(self, events: queue.SimpleQueue[tuple[WorkerEvent, Any]]) -> None:
        self.events = events
        self.slots: list[GameSlot] = []
        self.started = 0
        """Processes started so far: the next one's serial."""
        self.ignored = 0
        """Answers from processes already replaced."""

    def start(self, count: int) -> None:
        self.slots = [self._start(i) for i in range(count)]

    def _start(self, index: int) -> GameSlot:
        process = subprocess.Popen(
            [sys.executable, "-m", "cornerfarm.worker.slot"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
            start_new_session=True,
            env={**os.environ, PARENT_ENV: str(os.getpid())},
        )
        self.started += 1
        slot = GameSlot(index, process, self.started)
        threading.Thread(target=self._read, args=(slot,), daemon=True, name=f"slot-{index}").start()
        return slot

    def _read(self, slot: GameSlot) -> None:
        assert slot.process.stdout is not None
        for line in slot.process.stdout:
            try:
                answer = json.loads(line)
            except json.JSONDecodeError:
                answer = {"ok": False, "reason": "garbled slot answer"}
            self.events.put((WorkerEvent.SLOT, SlotAnswer(slot.index, slot.serial, answer)))
        code = slot.process.wait()
        died = {"ok": False, "died": True, "reason": f"game process exited with code {code}"}
        self.events.put((WorkerEvent.SLOT, SlotAnswer(slot.index, slot.serial, died)))

    def running(self) -> int:
        return sum(1 for s in self.slots if s.job is not None)

    def jobs(self) -> list[messages.Job]:
        """The jobs being played."""
        return [s.job for s in self.slots if s.job is not None]

    def free(self) -> list[GameSlot]:
        return [s for s in self.slots if s.job is None and not s.signalled]

    def dispatch(self, slot: GameSlot, job: messages.Job, workdir: Path) -> None:
        """Hand `job` to a free slot; a slot whose process is gone answers that at once."""
        slot.job = job
        slot.started = time.monotonic()
        # The game needs no lease token: it stays with the worker, which sends the result.
        played = msgspec.structs.replace(job, lease_token=messages.NO_TOKEN)
        line = json.dumps({"job": messages.job_to_dict(played), "workdir": str(workdir)})
        assert slot.process.stdin is not None
        try:
            slot.process.stdin.write(line + "\n")
            slot.process.stdin.flush()
        except (BrokenPipeError, OSError):
            gone = {"ok": False, "died": True, "reason": "game process was gone"}
            self.events.put((WorkerEvent.SLOT, SlotAnswer(slot.index, slot.serial, gone)))

    def take(self, event: SlotAnswer) -> tuple[messages.Job | None, float] | None:
        """The job the answering slot played and when it started; the slot is free again,
        and started anew if its process died. None for an answer from a process the slot
        no longer runs (its death was taken already)."""
        slot = self.slots[event.index]
        if event.serial != slot.serial:
            self.ignored += 1
            return None
        job, started = slot.job, slot.started
        slot.job = None
        if event.died or slot.signalled:  # a signalled process dies: never reuse it
            self.slots[event.index] = self._start(event.index)
        return job, started

    def stop_game(self, job_id: str, attempt: int) -> bool:
        """Stop the game a slot is playing for this attempt: SIGTERM to the slot's process,
        whose game backend then ends its processes on its way out. Its death reaches the
        event queue as any other (the slot is then started anew). Whether one was playing."""
        for slot in self.slots:
            job = slot.job
            if job is not None and (job.job_id, job.attempt) == (job_id, attempt):
                slot.signalled = True
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(slot.process.pid, signal.SIGTERM)
                return True
        return False

    def stop(self) -> None:
        """End every slot: idle ones by closing their input, playing ones by SIGTERM to
        their process group, and SIGKILL for any that does not end in time."""
        for slot in self.slots:
            if slot.process.poll() is None:
                try:
                    if slot.process.stdin:
                        slot.process.stdin.close()
                    if slot.job is not None:
                        os.killpg(slot.process.pid, signal.SIGTERM)
                    slot.process.wait(timeout=STOP_WAIT_S)
                except (subprocess.TimeoutExpired, ProcessLookupError, OSError):
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(slot.process.pid, signal.SIGKILL)
                    slot.process.wait()
