"""The ``export`` command's package: ``python -m fadnet_nas.export`` (its ``__main__``) re-exports a study.

What it writes is :mod:`fadnet_nas.search.export`'s; this package holds the command only, so that the library
module and the command do not share a file name.
"""
