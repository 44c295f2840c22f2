"""Tools over run logs: offline retiming ("what if") and metrics."""
