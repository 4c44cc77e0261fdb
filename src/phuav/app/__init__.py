"""The application: scenario files, the command line, files, plots, reports, sweeps."""
