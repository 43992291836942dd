"""The state panels of the operator's screen: one bordered box of text lines each."""
