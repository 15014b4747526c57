"""The browser viewer: the only package that imports viser."""
