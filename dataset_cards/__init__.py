"""Dataset card templates, one `<suite>.md` per suite (string.Template, filled by mmhub.hub)."""
