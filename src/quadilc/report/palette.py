"""One colour per controller, shared by every PNG and the HTML page.

Known controllers keep the same colour in every experiment, so a figure of one run reads like
a figure of another; a name the table does not know gets the next unused colour, in the
order the experiment lists its controllers. The desired path and trial 1 have their own
fixed styles, never used for a controller.
"""

from __future__ import annotations

from collections.abc import Iterable

#: The colour of the desired (reference) path, drawn dashed.
DESIRED_COLOR = "#000000"
#: The colour of trial 1 in path figures, a neutral grey under the last trial's colour.
FIRST_TRIAL_COLOR = "#a0a0a0"

#: Fixed colours of the registry's controllers (hex RGB), never grey or black, which are
#: the desired path and trial 1.
KNOWN: dict[str, str] = {
    "pid": "#1f77b4",
    "mpc": "#ff7f0e",
    "mpc-ilc": "#2ca02c",
    "mpc-ilc-paper": "#d62728",
    "smc-ilc": "#9467bd",
    "robust-ilc": "#8c564b",
    "mpc-ilc-kf": "#e377c2",
    "mpc-ilc-constrained": "#17becf",
    "mpc-ilc-clipped": "#bcbd22",
    "mpc-ilc-paper-time": "#f08080",
    "mpc-ilc-tanh": "#006d5b",
    "mpc-ilc-pd": "#4b0082",
    "smc": "#b07aa1",
}

#: Colours handed out, in order, to names :data:`KNOWN` does not list.
SPARE: tuple[str, ...] = ("#0b3d91", "#a6761d", "#1b9e77", "#e7298a", "#66a61e", "#e6ab02",
                          "#7570b3", "#d95f02", "#386cb0", "#bf5b17")


def controller_colors(names: Iterable[str]) -> dict[str, str]:
    """Colour (``"#rrggbb"``) of each controller in ``names``, in their order.

    Known names get their :data:`KNOWN` colour; the others the :data:`SPARE` colours not
    already taken in this set, cycling when there are more names than colours.
    """
    ordered = list(dict.fromkeys(names))
    taken = {KNOWN[n] for n in ordered if n in KNOWN}
    spare = [c for c in SPARE if c not in taken] or list(SPARE)
    out: dict[str, str] = {}
    i = 0
    for name in ordered:
        if name in KNOWN:
            out[name] = KNOWN[name]
        else:
            out[name] = spare[i % len(spare)]
            i += 1
    return out
