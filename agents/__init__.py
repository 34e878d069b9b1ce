"""Jobs run from the checkout (``python -m agents.<job>``): baseline, training, evaluation."""
