# Two workers per replica: more than two requests in flight on average means they queue.
- op: replace
  path: /spec/metrics
  value:
    - type: Pods
      pods:
        metric:
          name: graspd_in_flight
        target:
          type: AverageValue
          averageValue: "2"
