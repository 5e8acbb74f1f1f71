"""The report layer: terminal and Markdown tables, plots, and the files `calib run` writes."""
