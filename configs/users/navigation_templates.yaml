# What simulated users say about the navigation parameters (experiment A), by marker direction.
# θ_vase, θ_toy are CBF decay rates: -1 (smaller θ) keeps more distance, +1 allows closer
# (SPEC erratum 4). Every sentence must mean its marker to the bundled regex extractor with
# intents/navigation.yaml; tests/plugins/test_simulated_users.py checks each one.
templates:
  vase:
    -1:
      - Please keep away from the vase.
      - You are too close to the vase.
      - Can you separate from the vase?
      - Give the vase a wider berth.
      - Stay further from the vase, please.
      - Keep more distance from the vase.
      - Be more careful around the vase.
      - That was too near the vase.
    +1:
      - You can come closer to the vase.
      - You don't have to be so careful about the vase.
      - Please approach the vase.
      - No need to be so cautious around the vase.
      - You are too far from the vase.
      - It's fine to get nearer to the vase.
      - Relax a bit around the vase.
      - The vase is sturdy, you can pass nearer.
  toy:
    -1:
      - Please keep away from the toy.
      - You are too close to the toy.
      - Can you separate from the toy?
      - Give the toy a wider berth.
      - Stay further from the toy, please.
      - Keep more distance from the toy.
      - Be more careful around the toy.
      - That was too near the toy.
    +1:
      - You can come closer to the toy.
      - You don't have to be so careful about the toy.
      - Please approach the toy.
      - No need to be so cautious around the toy.
      - You are too far from the toy.
      - It's fine to get nearer to the toy.
      - Relax a bit around the toy.
      - The toy is sturdy, you can pass nearer.
