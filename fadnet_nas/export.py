"""``python -m fadnet_nas.export``: re-export a study's best.yaml, Pareto variants and plot.

>>> # python -m fadnet_nas.export --storage sqlite:///studies/fadnet.db --study-name NAME --tiers 25,40,66
"""

from .search.cli import main_export

if __name__ == "__main__":
    main_export()
