"""Every app's config schemas at once, for composing any config outside an app.

    import tdcr_mdn.cli.schemas  # noqa: F401
    with hydra.initialize_config_dir(config_dir=str(tdcr_mdn.cli.CONF_DIR), ...):
        cfg = hydra.compose("plan", overrides=[...])

Importing the apps registers their schemas (``tdcr_mdn.cli.register_configs``).
"""

from tdcr_mdn.cli import (
    bench,
    demo,
    evaluate,
    import_captures,
    plan,
    risk,
    simulate,
    train,
    train_risk,
)

APPS = (bench, demo, evaluate, import_captures, plan, risk, simulate, train, train_risk)
