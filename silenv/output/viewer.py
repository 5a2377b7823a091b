"""A window that shows pictures as they come (the env's ``render_mode="human"``), through pygame.

pygame is an optional dependency (``pip install 'silenv[viewer]'``), and a window needs a display:
:func:`check_viewer` says, before any window is opened, which of the two is missing. SDL's own
drivers without a screen (``SDL_VIDEODRIVER=dummy`` or ``offscreen``) count as a display, so the
viewer also runs headless, e.g. in tests. Closing the window stops the showing; the next
:meth:`Viewer.show` opens it again.
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np

from silenv.core.exceptions import RendererError

__all__ = ["Viewer", "check_viewer", "has_display"]

_HEADLESS_DRIVERS = ("dummy", "offscreen")


def has_display() -> bool:
    """Whether a window can open here: always outside Linux; on Linux, when DISPLAY or WAYLAND_DISPLAY is set
    (whether that display accepts windows is only known when one is opened)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def check_viewer() -> None:
    """Raise RendererError naming what is missing for a window: pygame, or a display."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no greeting on stdout
    try:
        import pygame  # noqa: F401
    except ImportError:
        raise RendererError("render_mode='human' shows a window through pygame, which is not installed: "
                            "pip install 'silenv[viewer]' (or pygame); or use render_mode='rgb_array'") from None
    driver = os.environ.get("SDL_VIDEODRIVER", "")
    if driver not in _HEADLESS_DRIVERS and not has_display():
        raise RendererError("render_mode='human' needs a display, and this machine has none (DISPLAY and "
                            "WAYLAND_DISPLAY are not set); use render_mode='rgb_array' (with gymnasium's "
                            "RecordVideo to save a video), or run under a desktop or xvfb-run")


class Viewer:
    """One pygame window, sized to the pictures shown in it."""

    def __init__(self, title: str = "silenv"):
        check_viewer()
        self.title = title
        self._screen: Any = None

    def show(self, rgb: np.ndarray) -> None:
        """Show an RGB ``uint8`` picture ``(H, W, 3)`` now."""
        import pygame

        if self._screen is None or self._screen.get_size() != (rgb.shape[1], rgb.shape[0]):
            pygame.display.init()
            pygame.display.set_caption(self.title)
            try:
                self._screen = pygame.display.set_mode((rgb.shape[1], rgb.shape[0]))
            except pygame.error as exc:
                raise RendererError(f"pygame could not open a window: {exc}; use render_mode='rgb_array' "
                                    "where there is no display") from None
        surface = pygame.surfarray.make_surface(np.ascontiguousarray(rgb.transpose(1, 0, 2)))
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        for event in pygame.event.get():  # keep the window responsive; closing it stops the showing
            if event.type == pygame.QUIT:
                self.close()
                break

    @property
    def is_open(self) -> bool:
        return self._screen is not None

    def close(self) -> None:
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            self._screen = None
