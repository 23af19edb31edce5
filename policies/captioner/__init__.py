"""The captioner: a sentence about what the robots did, from the pre- and post-action images' detected
regions and the joint trace (research chapter 5)."""
