"""``fsnet experiment recipe``: each row is the previous recipe with exactly its own change."""

from __future__ import annotations

from fsnet.tools.experiments.recipe import BUDGETS, ROWS, plan


def _recipe(spec) -> dict[str, object]:
    """The facts of a run the recipe study varies."""
    return {"pool_includes_self": spec.model.encoder.pool_includes_self,
            "points": (spec.model.n_points, spec.model.encoder.pool_rate, spec.train.sample.crop.n_points),
            "point_labels": spec.train.sample.point_labels,
            "head_mask": spec.train.head_mask,
            "lr_scales": (spec.train.optim.rotation_lr_scale, spec.train.optim.residual_lr_scale),
            "schedule": (spec.train.optim.lr_decay, spec.train.optim.lr_decay_every)}


def test_every_row_changes_one_fact_of_the_previous_recipe():
    budget = BUDGETS["small"]
    specs = {s.name: s for s in plan(budget)}
    assert len(specs) == len(ROWS) + 2  # before and after with two seeds
    before = _recipe(specs["before-s0"])
    assert before == {"pool_includes_self": True, "points": (512, 4, 512), "point_labels": "box",
                      "head_mask": "ground_truth", "lr_scales": (1.0, 1.0),
                      "schedule": (0.25, budget.lr_decay_every)}
    changed = {row: {k for k, v in _recipe(specs[f"{row}-s0"]).items() if v != before[k]}
               for row in ("head-rates", "predicted-mask", "halving", "mask-labels", "pooling", "coarse")}
    assert changed == {"head-rates": {"lr_scales"}, "predicted-mask": {"head_mask"},
                       "halving": {"schedule"}, "mask-labels": {"point_labels"},
                       "pooling": {"pool_includes_self"}, "coarse": {"points"}}
    after = _recipe(specs["after-s1"])
    assert after == {"pool_includes_self": False, "points": (512, 4, 512), "point_labels": "mask",
                     "head_mask": "predicted", "lr_scales": (20.0, 10.0), "schedule": (0.5, budget.steps // 5)}
    assert _recipe(specs["coarse-s0"])["points"] == (768, 3, 768)
    assert specs["before-s0"].train.seed == 0 and specs["before-s1"].train.seed == 1
