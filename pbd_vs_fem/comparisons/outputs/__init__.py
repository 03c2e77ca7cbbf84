"""Outputs: figures, tables, the report, the published numbers and VTU files."""
