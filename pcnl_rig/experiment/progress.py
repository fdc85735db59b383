"""The progress display: current trial and phase, depth, force, time left (rich), refreshed by the runner's loop."""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType

from rich.console import Console
from rich.live import Live
from rich.table import Table


@dataclass(frozen=True, slots=True)
class ProgressSnapshot:
    """What the operator sees."""

    trial: int
    n_trials: int
    site: str
    phase: str
    depth_mm: float
    force_n: float
    time_left_s: float
    failed: int = 0


class ProgressSink:
    """Receives progress snapshots; the base class shows nothing (tests, --quiet)."""

    def update(self, snapshot: ProgressSnapshot) -> None:
        """Show ``snapshot`` (called a few times a second from the runner's thread)."""

    def message(self, text: str) -> None:
        """Show a line above the live display (trial results, trips)."""

    def __enter__(self) -> ProgressSink:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        return None


class RichProgress(ProgressSink):
    """A live rich panel on the console."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self._live = Live(console=console, refresh_per_second=8, transient=True)

    def _render(self, s: ProgressSnapshot) -> Table:
        table = Table.grid(padding=(0, 2))
        for _ in range(6):
            table.add_column()
        m, sec = divmod(max(s.time_left_s, 0.0), 60.0)
        table.add_row(f"[bold]trial {s.trial}/{s.n_trials}[/] {s.site}", f"phase [cyan]{s.phase}[/]",
                      f"depth {s.depth_mm:7.1f} mm", f"force {s.force_n:7.2f} N",
                      f"time left {int(m)}:{sec:04.1f}", f"[red]{s.failed} failed[/]" if s.failed else "")
        return table

    def update(self, snapshot: ProgressSnapshot) -> None:
        self._live.update(self._render(snapshot))

    def message(self, text: str) -> None:
        self._live.console.print(text)

    def __enter__(self) -> RichProgress:
        self._live.__enter__()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._live.__exit__(exc_type, exc, tb)
