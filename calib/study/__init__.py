"""The paper's simulated study (Section V): trials, cases and the paper's printed figures."""
