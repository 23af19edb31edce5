"""`describe`: five bimanual tasks whose episodes a captioner describes. So far `language` (the
descriptions' templates and synonyms, and the inverse parser that scores a generated sentence);
the scenes, experts and suite come next."""
