"""The analysis layer: identifiability, base parameters, predicted accuracy, outliers and pose selection."""
