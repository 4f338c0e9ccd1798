"""Output: results folders and files, reports, figures, maps and animations."""
