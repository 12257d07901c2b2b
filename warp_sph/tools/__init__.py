"""Floor 5, the tools on top: studies (rows, executors, analysis, figures), stability maps and verification."""
