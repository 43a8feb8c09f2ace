"""Place recognition components: a descriptor per frame, matched by dot product."""
