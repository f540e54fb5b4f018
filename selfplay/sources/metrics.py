"""The actors' evaluation cache figures (``cache/*``), as every backend reports them."""

from __future__ import annotations


def cache_metrics(actor) -> dict[str, float]:
    """The actor's evaluation cache figures (``cache/*``), where its search model has one."""
    evaluator = getattr(actor.model, "evaluator", None)
    if not hasattr(evaluator, "hit_rate"):
        return {}
    return {"cache/hits": float(evaluator.hits), "cache/misses": float(evaluator.misses),
            "cache/hit_rate": evaluator.hit_rate}


def merge_cache_metrics(parts: list[dict[str, float]]) -> dict[str, float]:
    """Several actors' ``cache_metrics`` as one: hits and misses summed, the hit rate of the sums."""
    if not any(parts):
        return {}
    hits = sum(p.get("cache/hits", 0.0) for p in parts)
    misses = sum(p.get("cache/misses", 0.0) for p in parts)
    return {"cache/hits": hits, "cache/misses": misses,
            "cache/hit_rate": hits / (hits + misses) if hits + misses else 0.0}
