"""The bundled sample case: a synthetic fractured right hemipelvis and its analytic truth."""
