"""Co-simulation orchestration: the master algorithm over fmpy, systems, scenarios, results, CLI."""
