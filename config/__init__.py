"""The example rigs, installed as ``wamt.rigs`` so that ``wamt serve`` finds them by name."""
