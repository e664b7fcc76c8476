"""The attribution OpenStreetMap's licence asks for, written once: every output that shows
or carries map data (mission files, pictures, the report page) says it."""

__all__ = ["OSM"]

#: OpenStreetMap data is under the Open Database License 1.0.
OSM = "(c) OpenStreetMap contributors, ODbL"
