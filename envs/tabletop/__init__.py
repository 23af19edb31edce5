"""`tabletop`: instruction following - pick the named cup, pour into the named bowl. `suite` (schema,
options), `env` (sub-task environment, recorded demonstration), `world` (placement, lighting, ground
truth, image boxes), `scene` (bowls, cups, balls), `objects` (the 23 classes, scene sampler), `expert`
(side grasp, pour about the mouth), `language` (templates, synonyms, description rules), `success`
(the research's predicates)."""
