"""The progress bar of every long command: rich's, drawn from the first task on."""

from rich.progress import Progress

__all__ = ["LazyProgress"]


class LazyProgress(Progress):
    """A rich `Progress` that starts drawing when its first task is added, so an error raised before any progress
    (bad input, a busy folder) prints its one line and nothing else."""

    def __enter__(self) -> "LazyProgress":
        return self

    def __exit__(self, *exc) -> None:
        if self.live.is_started:
            self.stop()

    def add_task(self, *args, **kwargs):
        if not self.live.is_started:
            self.start()
        return super().add_task(*args, **kwargs)
