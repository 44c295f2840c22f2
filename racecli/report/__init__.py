"""`race report`: a self-contained HTML report (and terminal/Markdown summaries)."""
