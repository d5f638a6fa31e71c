# Initial feedback gains (cpgrl.cpg.feedback.ActorConfig).
preset: zero
seed: ${seed}
