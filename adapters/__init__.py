"""Output adapters shipped with wamt; each registers under the entry-point group ``wamt.adapters``."""
