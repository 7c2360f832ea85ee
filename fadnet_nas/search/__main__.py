"""``python -m fadnet_nas.search``: see :mod:`fadnet_nas.search.cli`."""

from .cli import main_search

if __name__ == "__main__":
    main_search()
