"""The pages of silo-uq, one module each, built from a result object of
:mod:`silo_uq.workflow`: ``figure_jobs(result)`` (the figures to draw, where
the page has any) and ``build(result, drawn)`` (the HTML, given the figures
drawn)."""
