from benchmarks import robot_render, trainer_speed

for line in trainer_speed.run() + robot_render.run():
    print(line, flush=True)
