"""The product's version: one place, read by the report, the exports and the API."""

__version__ = "0.1.0"
