"""The bundled experiment configs, intents and templates (``chatmpc:NAME`` in configs)."""
