"""The platform's services: what the routes and the tasks do, on a session they are given."""
