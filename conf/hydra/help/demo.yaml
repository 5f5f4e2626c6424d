# tdcr-demo --help (template: conf/hydra/default.yaml)
app_name: tdcr-demo
header: |
  tdcr-demo: solve a few tendon-displacement configurations with gravity and draw them:
  reports/robot_demo.png and reports/robot_demo.json.

  Usage: tdcr-demo [group=option ...] [key=value ...]
    tdcr-demo
    tdcr-demo 'configurations_mm=[[0,0,0,0],[6,0,0,0]]'
