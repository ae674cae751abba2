"""Controllers of mrinav (installed as ``mrinav.controllers``)."""
