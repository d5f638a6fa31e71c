# Initial feedback gains (cpgrl.cpg.feedback.ActorConfig).
preset: taga
seed: ${seed}
