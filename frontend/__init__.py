"""The shared front-end: wheel preintegration and visual tracking (issue 4, not built yet)."""
