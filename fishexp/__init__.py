"""fishexp."""
