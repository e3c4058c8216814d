# recorder parameters. The launch script sets `output` from --out.
recorder:
  ros__parameters:
    output: ''                 # bag folder; empty: do not record
    topics: [all]              # 'all': every topic of the graph
