"""Report building blocks: figures (matplotlib, no screen needed) and self-contained HTML."""
from .html import HtmlReport

__all__ = ["HtmlReport"]
