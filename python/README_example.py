import revdmp

demo = revdmp.load_demonstration("data/pick_place.csv")
model = revdmp.learn(demo)                                 # reversible DMP, least squares
t, Y = revdmp.rollout(model, dt=0.01, speed="0:1,1.5:-1")  # forward 1.5 s, then back
print(model, "ends at", Y[-1], "started at", demo.Y[0])
