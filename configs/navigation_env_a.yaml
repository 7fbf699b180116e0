# Environment A: vase (-1, -3), toy (-3, -1), start [-5, -5, 0, 0].
extends: navigation_base.yaml
name: navigation_env_a
