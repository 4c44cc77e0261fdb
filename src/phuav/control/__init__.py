"""Controllers and their analysis: EB-PBC, baselines, equilibria, actuator limits."""
