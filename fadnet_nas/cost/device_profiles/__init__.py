"""The built-in device profiles, fitted on the FADNet++ paper's runtimes (package data)."""
