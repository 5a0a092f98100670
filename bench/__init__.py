"""perdpp-bench's command line, benchmark grids, results store and leaderboards."""
