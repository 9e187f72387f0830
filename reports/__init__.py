"""Reports a technician reads at a glance: rendered contact sheets, residual heatmaps, videos, HTML pages."""
from reports.html import HtmlReport

__all__ = ["HtmlReport"]
