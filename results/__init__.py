"""results: presentation of sweeps and maps — the reduction into the map, figures, the HTML report, the thesis's
chapters, re-ranking, validation and export (the ``python -m results.*`` commands)."""
