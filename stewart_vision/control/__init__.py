"""Control: the example leg controller that closes the loop through the vision leg lengths.
Imports ``geometry``."""
