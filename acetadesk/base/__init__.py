"""Infrastructure under every layer: progress and cancel, errors, paths, logs, atomic files, memory,
child processes."""
