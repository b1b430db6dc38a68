"""Plugins and parameters: the plugin database and sets, parameter sets, where configuration lives."""
