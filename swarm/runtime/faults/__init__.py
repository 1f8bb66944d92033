"""Fault injection as a product feature, Jepsen's way: a nemesis is an injector, a schedule
and a heal. ``schedule`` parses and checks a fault schedule, ``netns`` gives every process its
own network namespace (cuts, loss, bandwidth), ``inject`` forges hostile bus input,
``nemesis`` applies and heals the schedule during a run, ``guardian`` heals whatever is left
if the launcher itself dies, ``chaos`` draws seeded random schedules."""
