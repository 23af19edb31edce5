"""`describe`: five bimanual tasks (pick, pour, exchange, open, twist) whose episodes a captioner
describes. `language` (the descriptions' templates, synonyms and the inverse parser that scores a
generated sentence), `objects` (the ten objects and six colours), `models` (their MuJoCo bodies:
the jar's screw lid, the saucepan's loose lid), `world` (both arms, scenes painted per episode),
`expert` (the five scripted demonstrators, either arm). The suite itself (scene sampling, schema,
recording) is not registered yet."""
