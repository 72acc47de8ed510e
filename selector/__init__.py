"""The Selector (the paper's online part): which formation to use against an opponent.

`placement.py` is the pure core (rows in, a Selection out); `data.py` reads what it needs
from a campaign database through the store, or from a game log, or a bus query; `live.py`
places the opponent during a match from what a monitor client of rcssserver sees.
Both the coordinator's queryable (handed a Selector by the command line) and
`cornerfarm select` use it. It imports `common` and the coordinator's store and table,
which never import it.
"""
