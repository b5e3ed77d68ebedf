"""Speed measurements of the balance lab (``make bench``); never pass/fail."""
