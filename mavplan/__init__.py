"""mavplan: robust anti-jamming trajectory planning for fixed-wing UAV teams.

The flow, one module per stage::

    scenario  -> optimize -> check -> mission -> link
    (load)       (BCD)       (exact)  (items,    (upload,
                                       files)     verify)

``model`` holds the pure-numpy physics shared by the optimizer and the checker.
"""

__version__ = "0.1.0"
