# Initial feedback gains (cpgrl.cpg.feedback.ActorConfig).
preset: random_small
seed: ${seed}
