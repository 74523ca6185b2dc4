"""The pytest suite; test modules mirror the modules they test."""
