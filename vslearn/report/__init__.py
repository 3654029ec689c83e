"""Human reports: Markdown tables and PNG figures (camera strips, top views, success bars)."""
