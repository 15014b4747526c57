"""One notification on one browser page: the one way the viewer's panels report to a person (its
own module, below the panels: the main controls (:mod:`cc_viz.viz.gui`) and the upload panel both use it)."""

from __future__ import annotations


def notify(client, title: str, body: str, level: str = "info") -> None:
    """One notification on one client; errors stay until closed."""
    color = {"error": "red", "warning": "yellow", "info": "blue"}[level]
    client.add_notification(title, body, color=color, with_close_button=True,
                            auto_close_seconds=None if level == "error" else 8.0)
